"""The report's unsafe lane changes: counts by kind and gap, the rate's interval, the seeds,
from hand-built rows with the answers worked out by hand."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # benchmarks/ is not an installed package

from benchmarks.experiment.conditions import CONDITIONS  # noqa: E402
from benchmarks.experiment.lane_change_safety import (  # noqa: E402
    unsafe_breakdown,
    unsafe_lane_changes,
)


def _event(gap, completed=True):
    return {"min_gap": gap, "completed": completed, "safe": bool(completed and gap >= 5.0)}


ROWS = [
    {"seed": 5, "collision": False, "lane_change_events": [_event(7.0), _event(-1.2), _event(3.0)]},
    {"seed": 3, "collision": True, "lane_change_events": [_event(12.0, completed=False)]},
    {"seed": 9, "collision": True, "lane_change_events": [_event(0.0), _event(2.5)]},
    {"seed": 4, "collision": False, "lane_change_events": []},
]


def test_unsafe_lane_changes_by_kind_and_gap():
    b = unsafe_breakdown(ROWS)
    # 6 executed, 1 safe (seed 5's 7.0 m); the crash mid-manoeuvre is unsafe at any gap;
    # a gap of exactly 0 m or 2.5 m falls in the bin it opens
    assert (b["executed"], b["unsafe"], b["unfinished"]) == (6, 5, 1)
    assert (b["gap < 0 m"], b["0 – 2.5 m"], b["2.5 – 5 m"]) == (1, 1, 2)
    assert b["unsafe_seeds"] == [3, 5, 9] and b["collision_seeds"] == [3, 9]
    assert unsafe_breakdown([])["executed"] == 0


def test_the_section_gives_the_rate_s_wilson_interval_and_the_seeds():
    groups = {("main", "mpcbuilder"): {"rows": ROWS}, ("main", "direct"): {"rows": []}}
    lines = unsafe_lane_changes(groups, [CONDITIONS["main"]])
    body = [ln for ln in lines if ln.startswith("| `main`")]
    # 5/6 = 83.33 %; Wilson at z = 1.96: centre (5/6 + 1.96^2/12) / (1 + 1.96^2/6) =
    # 0.7032, half-width 1.96 sqrt(5/216 + 1.96^2/144) / 1.6403 = 0.2667
    assert body == [
        "| `main` | LVLM-MPCBuilder | 6 | 5 | 83.33 [43.65, 96.99] | 1 | 1 | 1 | 2 "
        "| 3: 3, 5, 9 | 2: 3, 9 |"
    ]  # a method without finished episodes has no row
