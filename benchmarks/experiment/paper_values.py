"""The paper's published numbers (Tables II and III, Fig. 7), the reference column of the report.

They appear in the report only as labelled reference values next to ours; nothing of ours
is ever taken from here.
"""

from __future__ import annotations

from typing import Any

__all__ = ["PAPER"]

#: Reference values from the paper (GPT-4o planner, 30 episodes of 50 s). Table II:
#: ``main``; Table III: differences ``no_safety - main`` (and three absolute counts for the
#: proposed method); Section V-C-2: rejections with and without the iOCP.
PAPER: dict[str, Any] = {
    "table2": {
        "pid": {
            "planning_steps": 728,
            "lane_change_decisions": 138,
            "success": (4, 30),
            "safe_lc_pct": 91.3,
        },
        "direct": {
            "planning_steps": 860,
            "lane_change_decisions": 134,
            "success": (30, 30),
            "safe_lc_pct": 94.8,
        },
        "mpcbuilder": {
            "planning_steps": 832,
            "lane_change_decisions": 133,
            "assisted": 7,
            "rejected": 2,
            "success": (30, 30),
            "safe_lc_pct": 100.0,
        },
    },
    "table3": {
        "pid": {"d_success": (-3, 30), "d_safe_lc_pct": -15.0},
        "direct": {"d_success": (-2, 30), "d_safe_lc_pct": -20.8},
        "mpcbuilder": {
            "lane_change_decisions": 158,
            "assisted": 52,
            "rejected": 10,
            "d_success": (0, 30),
            "d_safe_lc_pct": 0.0,
        },
    },
    # "without iOCP assistance there were 17 rejections, whereas with iOCP only two".
    "fig7": {"rejected_without_iocp": 17, "rejected_with_iocp": 2},
    # "only (133 - 9) / 133 = 93.2 % of the lane changes decided by the LVLM satisfied the
    # safety constraints at the moment of decision" (9 = assisted + rejected).
    "unsafe_at_decision": (9, 133),
}

# Plot file names (relative to the report).
