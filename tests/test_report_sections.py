"""The report's near-miss and definition tables on rows written by hand."""

from __future__ import annotations

import dataclasses

from benchmarks.experiment.aggregate import NEAR_MISS, optional_total, worst
from benchmarks.experiment.conditions import CONDITIONS, literal_part_condition
from benchmarks.experiment.sections import metric_choices, near_misses

ROWS = [  # three episodes; None is how the JSONL writes inf
    {"seed": 100, "min_front_gap_m": 6.5, "min_front_gap_iocp_m": None, "idle_in_lane_change": 1},
    {"seed": 101, "min_front_gap_m": 1.3, "min_front_gap_iocp_m": 2.0, "idle_in_lane_change": 0},
    {"seed": 102, "min_front_gap_m": 4.0, "min_front_gap_iocp_m": 1.8},  # an older row
]


def test_the_report_reads_every_near_miss_figure_of_the_metrics():
    from mpcbuilder.driving.envs.metrics import CLEARANCE_NEAR_MISS

    assert NEAR_MISS[4:] == CLEARANCE_NEAR_MISS  # aggregate.py writes them out (no JAX)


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
        "min_clearance_m": (0.08, 3),
        "min_ttc_path_s": (0.3, 3),
        "min_clearance_iocp_m": None,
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
    assert "| `main` | LVLM-MPCBuilder | 0.08 (seed 3) | 0.30 (seed 3) | – |" in lines
    old_run = {k: v for k, v in agg.items() if "clearance" not in k and "path" not in k}
    assert "| `main` | LVLM-MPCBuilder | – | – | – |" in near_misses(
        {("main", "mpcbuilder"): old_run}, [CONDITIONS["main"]]
    )
    lines = metric_choices(aggs, [CONDITIONS["main"]])
    assert "| `main` | LVLM-MPCBuilder | 2 | – | – | ∞ | 7 | 1 | 0 |" in lines


def _episode(seed, collision, distance, executed=2, safe=2, offroad=False):
    return {
        "seed": seed,
        "collision": collision,
        "offroad": offroad,
        "travel_distance_m": distance,
        "lane_changes_executed": executed,
        "safe_lane_changes": safe,
    }


def test_options_are_compared_with_main_seed_by_seed():
    from benchmarks.experiment.options_report import option_conditions, options_section

    main = [_episode(1, True, 100.0, 2, 1), _episode(2, False, 900.0), _episode(3, False, 800.0)]
    braking = [_episode(1, False, 880.0), _episode(2, False, 910.0), _episode(3, True, 300.0)]
    groups = {
        ("main", "mpcbuilder"): {"rows": main},
        ("measured_braking", "mpcbuilder"): {"rows": braking + [_episode(4, True, 0.0)]},
    }
    names = ("main", "no_iocp", "literal", "braking_leader", "measured_braking", "ess_floor")
    conditions = [CONDITIONS[c] for c in names]
    # braking_leader is main's ACC by name; literal changes more than an option
    assert [c.name for c in option_conditions(conditions)] == ["measured_braking", "ess_floor"]
    reach_only = dataclasses.replace(
        CONDITIONS["main"], name="reach", engage_at_safe_distance=False
    )
    paper_acc = literal_part_condition("braking_leader")
    assert option_conditions([reach_only, paper_acc]) == [reach_only, paper_acc]
    lines = options_section(groups, conditions)
    # seeds 1..3 only (seed 4 has no main episode); seed 1's collision gone, seed 3's new;
    # 1 unsafe of 6 executed: Wilson's upper bound (1/6 + z^2/12 + z sqrt(5/216 + z^2/144))
    # / (1 + z^2/6) with z = 1.96 is 56 %; 0 of 6: 39 %. The distance differences 780, 10
    # and -500 have the mean 96.7.
    (table_row,) = [x for x in lines if x.startswith("| LVLM-MPCBuilder")]
    cells = [c.strip() for c in table_row.strip("|").split("|")]
    assert cells[:7] == [
        "LVLM-MPCBuilder",
        "`measured_braking`",
        "3",
        "1 → 1",
        "1 / 1",
        "0 → 0",
        "1/6 (≤ 56 %) → 0/6 (≤ 39 %)",
    ]
    assert cells[7].startswith("96.7 [") and cells[8] == "3"
    assert options_section(groups, conditions[:2]) == []  # no option run: no section
