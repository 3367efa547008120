"""The report's unsafe lane changes and collisions: how many, how close, the rate's bound.

At a few dozen episodes "100 % safe" is a statement about a handful of lane changes; at
thousands, the unsafe ones that turn up are the finding. This section counts them per
condition and method by how they were unsafe — cut short by a crash or leaving the road
(*unfinished*), or completed with the smallest target-lane bumper gap in a bin (below 0 m:
the bodies overlapped along the lane; 0 – 2.5 m; 2.5 – 5 m, the threshold) — gives the
unsafe rate's 95 % Wilson interval (its upper end is what a claim of safety can say),
and names the seeds, so each can be replayed on highway-env
(``python -m benchmarks.episode_trace``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from benchmarks.experiment.conditions import Condition
from benchmarks.experiment.markdown import row
from benchmarks.experiment.sections import per_method
from benchmarks.experiment.stats import wilson

__all__ = ["GAP_BINS", "SEEDS_SHOWN", "unsafe_breakdown", "unsafe_lane_changes"]

#: A completed unsafe lane change's bin by its smallest gap: ``(label, upper end [m])``,
#: the first whose upper end the gap is below (a completed lane change is unsafe below 5 m).
GAP_BINS = (("gap < 0 m", 0.0), ("0 – 2.5 m", 2.5), ("2.5 – 5 m", float("inf")))

#: Seeds listed per cell; the rest are counted.
SEEDS_SHOWN = 8


def unsafe_breakdown(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The unsafe lane changes of ``rows`` by kind, and the seeds they and collisions are in.

    Returns:
      ``executed``, ``unsafe`` (lane changes), ``unfinished``, one count per
      :data:`GAP_BINS` label (completed unsafe lane changes by smallest gap),
      ``unsafe_seeds`` and ``collision_seeds`` (sorted, each seed once).
    """
    out: dict[str, Any] = {"executed": 0, "unsafe": 0, "unfinished": 0}
    out.update(dict.fromkeys((label for label, _ in GAP_BINS), 0))
    unsafe_seeds, collision_seeds = set(), set()
    for r in rows:
        events = r.get("lane_change_events") or []
        out["executed"] += len(events)
        if r.get("collision"):
            collision_seeds.add(r["seed"])
        for e in events:
            if e["safe"]:
                continue
            out["unsafe"] += 1
            unsafe_seeds.add(r["seed"])
            if not e.get("completed", True):  # rows before unfinished LCs: all completed
                out["unfinished"] += 1
                continue
            gap = e["min_gap"]
            out[next(label for label, upper in GAP_BINS if gap < upper)] += 1
    out["unsafe_seeds"] = sorted(unsafe_seeds)
    out["collision_seeds"] = sorted(collision_seeds)
    return out


def _seeds(seeds: list[int]) -> str:
    if not seeds:
        return "–"
    shown = ", ".join(str(s) for s in seeds[:SEEDS_SHOWN])
    more = len(seeds) - SEEDS_SHOWN
    return f"{len(seeds)}: {shown}" + (f" (+{more})" if more > 0 else "")


def unsafe_lane_changes(groups: dict, conditions: Sequence[Condition]) -> list[str]:
    """The section: one row per (condition, method) with finished episodes."""
    breakdowns = {k: unsafe_breakdown(g["rows"]) for k, g in groups.items() if g["rows"]}
    out = [
        "## Unsafe lane changes and collisions",
        "",
        "Every executed lane change that was not safe, by how: *unfinished* (a crash or "
        "leaving the road before the ego settled in the target lane), or completed with "
        "the smallest bumper gap to the target lane's leader or follower below 0 m (the "
        "bodies overlapped along the lane, beside each other), in [0, 2.5) m or in "
        "[2.5, 5) m. *Unsafe rate*: unsafe over executed lane changes, with its 95 % "
        "Wilson interval (lane changes pooled over episodes); with none unsafe, its upper "
        "end is the rate a claim of safety can rule out. Seeds: how many episodes, then "
        "the first of them, to replay with `python -m benchmarks.episode_trace`.",
        "",
        row(
            "condition",
            "method",
            "LCs executed",
            "unsafe",
            "unsafe rate [%], 95 % CI",
            "unfinished",
            *(label for label, _ in GAP_BINS),
            "episodes with an unsafe LC",
            "episodes with a collision",
        ),
        "|---|---|---:|---:|---:|---:|" + "---:|" * len(GAP_BINS) + "---|---|",
    ]

    def cells(b: dict[str, Any]) -> tuple:
        rate = wilson(b["unsafe"], b["executed"])
        ci = (
            "–"
            if not b["executed"]
            else f"{100 * rate.estimate:.2f} [{100 * rate.low:.2f}, {100 * rate.high:.2f}]"
        )
        return (
            b["executed"],
            b["unsafe"],
            ci,
            b["unfinished"],
            *(b[label] for label, _ in GAP_BINS),
            _seeds(b["unsafe_seeds"]),
            _seeds(b["collision_seeds"]),
        )

    return out + per_method(breakdowns, conditions, cells)
