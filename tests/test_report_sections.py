"""The report's near-miss and definition tables on rows written by hand."""

from __future__ import annotations

from benchmarks.experiment.aggregate import optional_total, worst
from benchmarks.experiment.conditions import CONDITIONS
from benchmarks.experiment.sections import metric_choices, near_misses

ROWS = [  # three episodes; None is how the JSONL writes inf
    {"seed": 100, "min_front_gap_m": 6.5, "min_front_gap_iocp_m": None, "idle_in_lane_change": 1},
    {"seed": 101, "min_front_gap_m": 1.3, "min_front_gap_iocp_m": 2.0, "idle_in_lane_change": 0},
    {"seed": 102, "min_front_gap_m": 4.0, "min_front_gap_iocp_m": 1.8},  # an older row
]


def test_worst_is_the_smallest_finite_value_with_its_seed():
    assert worst(ROWS, "min_front_gap_m") == (1.3, 101)
    assert worst(ROWS, "min_front_gap_iocp_m") == (1.8, 102)
    assert worst(ROWS, "min_ttc_s") is None  # no row has it
    assert optional_total(ROWS, "idle_in_lane_change") == 1  # 1 + 0, the old row skipped
    assert optional_total(ROWS, "membership_differs_steps") is None


def test_near_miss_and_definition_tables_show_the_worst_case_and_dashes_for_old_runs():
    agg = {
        "min_front_gap_m": (1.3, 101),
        "min_ttc_s": (0.27, 121),
        "min_front_gap_iocp_m": None,
        "min_ttc_iocp_s": None,
        "lane_changes_unfinished": 2,
        "idle_in_lane_change": None,
        "idle_in_lane_change_unsafe": None,
        "idle_in_lane_change_min_gap_m": None,
        "membership_differs_steps": 7,
        "membership_differs_decisions": 1,
        "membership_verdict_differs_decisions": 0,
        "lesser_evil": 3,
        "aborted": 1,
        "abort_declined": None,
    }
    aggs = {("main", "mpcbuilder"): agg}
    lines = near_misses(aggs, [CONDITIONS["main"]])
    assert (
        "| `main` | LVLM-MPCBuilder | 1.30 (seed 101) | 0.27 (seed 121) | – | – | 3 | 1 | – |"
        in lines
    )
    lines = metric_choices(aggs, [CONDITIONS["main"]])
    assert "| `main` | LVLM-MPCBuilder | 2 | – | – | ∞ | 7 | 1 | 0 |" in lines
