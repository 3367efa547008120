"""From per-episode rows to per-group totals, rates and intervals (the report's numbers).

Pure functions of the rows, sorted by seed before any statistic, so the same rows give the
same numbers whatever order or backend produced them. Failed episodes (failure records of
:mod:`~benchmarks.experiment.records`) are grouped beside the rows and counted, never mixed
into a count or a rate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from benchmarks.experiment.conditions import EpisodeSpec
from benchmarks.experiment.stats import bootstrap_ci, wilson

__all__ = ["aggregate", "group_rows", "inf_if_none"]


def group_rows(
    specs: Sequence[EpisodeSpec],
    rows: dict[str, dict[str, Any]],
    failures: dict[str, dict[str, Any]] | None = None,
) -> dict[tuple[str, str], dict[str, Any]]:
    """``(condition, method) -> {"rows": [...], "failed": [...], "expected": n}``.

    ``rows`` are the finished episodes' rows, ``failed`` the failure records of the
    episodes that failed every attempt (a key with a row is never also failed), each
    sorted by seed.
    """
    failures = failures or {}
    groups: dict[tuple[str, str], dict[str, Any]] = {}
    for spec in specs:
        g = groups.setdefault(
            (spec.condition, spec.method), {"rows": [], "failed": [], "expected": 0}
        )
        g["expected"] += 1
        if spec.key in rows:
            g["rows"].append(rows[spec.key])
        elif spec.key in failures:
            g["failed"].append(failures[spec.key])
    for g in groups.values():
        g["rows"].sort(key=lambda r: r["seed"])
        g["failed"].sort(key=lambda r: r["seed"])
    return groups


#: Per-episode counts that rows written before these metrics existed do not have.
LATER_COUNTS = (
    "lane_changes_unfinished",
    "idle_in_lane_change",
    "idle_in_lane_change_unsafe",
    "membership_differs_steps",
    "membership_differs_decisions",
    "membership_verdict_differs_decisions",
)
#: MPC Builder's switches beyond Algorithm 2 (the lesser-evil rule) and its aborts.
SWITCH_COUNTS = ("lesser_evil", "aborted", "abort_declined")


#: Per-episode minima shown as near misses: whole episode and over the iOCP's steps (own
#: lane's leader), and between bodies, any car (``metrics.CLEARANCE_NEAR_MISS``, written
#: out: this module imports no JAX).
NEAR_MISS = (
    "min_front_gap_m",
    "min_ttc_s",
    "min_front_gap_iocp_m",
    "min_ttc_iocp_s",
    "min_clearance_m",
    "min_ttc_path_s",
    "min_clearance_iocp_m",
)


def worst(rows: Sequence[dict[str, Any]], field: str) -> tuple[float, int] | None:
    """The smallest finite ``field`` over the rows and the seed it came from; None when no
    row has a finite value (``null`` in the JSONL stands for ``inf``)."""
    found = [(float(r[field]), r["seed"]) for r in rows if r.get(field) is not None]
    found = [f for f in found if math.isfinite(f[0])]
    return min(found) if found else None


def least(rows: Sequence[dict[str, Any]], field: str) -> float | None:
    """The smallest finite ``field`` over the rows (:func:`worst` without the seed)."""
    found = worst(rows, field)
    return None if found is None else found[0]


def optional_total(rows: Sequence[dict[str, Any]], field: str) -> int | None:
    """The total of ``field`` over the rows that have it; None when none has it."""
    values = [r[field] for r in rows if r.get(field) is not None]
    return int(sum(values)) if values else None


def inf_if_none(x: float | None) -> float:
    return math.inf if x is None else float(x)


def aggregate(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Totals, rates with Wilson intervals and means with bootstrap intervals.

    Rates over lane changes (safe-LC, unsafe at decision) pool the lane changes of all
    episodes, as the paper's percentages do; their Wilson interval treats lane changes as
    independent, which they are not quite within one episode (it is a little narrow).
    """
    rows = sorted(rows, key=lambda r: r["seed"])
    n = len(rows)

    def total(field: str) -> int:
        return int(sum(r[field] for r in rows))

    k_success = sum(bool(r["success"]) for r in rows)
    executed, safe = total("lane_changes_executed"), total("safe_lane_changes")
    decisions, unsafe = total("lane_change_decisions"), total("unsafe_lane_change_decisions")
    ttc = np.array([inf_if_none(r["min_ttc_s"]) for r in rows])
    p50 = [r["controller_latency_ms"].get("p50") for r in rows if r["controller_latency_ms"]]
    p99 = [r["controller_latency_ms"].get("p99") for r in rows if r["controller_latency_ms"]]
    return {
        "episodes": n,
        "planning_steps": total("planning_steps"),
        "lane_change_decisions": decisions,
        "lane_changes_executed": executed,
        "safe_lane_changes": safe,
        "assisted": total("assisted"),
        "rejected": total("rejected"),
        "refused": total("refused"),
        "reckless_decisions": total("reckless_decisions"),
        "planner_fallbacks": total("planner_fallbacks"),
        "success_k": k_success,
        "collisions": sum(bool(r["collision"]) for r in rows),
        "offroad": sum(bool(r["offroad"]) for r in rows),
        "success": wilson(k_success, n),
        "safe_lc": wilson(safe, executed),
        "unsafe_at_decision": wilson(unsafe, decisions),
        "unsafe_decisions": unsafe,
        "travel_distance": bootstrap_ci([r["travel_distance_m"] for r in rows]),
        "mean_speed": bootstrap_ci([r["mean_speed_mps"] for r in rows]),
        "rms_jerk": bootstrap_ci([r["rms_jerk_mps3"] for r in rows]),
        "min_ttc": float(ttc.min()) if n else math.nan,
        "median_min_ttc": float(np.median(ttc)) if n else math.nan,
        "latency_p50": float(np.median(p50)) if p50 else math.nan,
        "latency_p99": float(np.max(p99)) if p99 else math.nan,
        "compilations": total("compilations"),
        # keys added with issue #14's metric fixes; None for rows from older runs
        **{k: optional_total(rows, k) for k in LATER_COUNTS + SWITCH_COUNTS},
        "idle_in_lane_change_min_gap_m": least(rows, "idle_in_lane_change_min_gap_m"),
        # near misses: the closest episode's figure and its seed (None: no such rows)
        **{k: worst(rows, k) for k in NEAR_MISS},
        "wall_s": float(sum(r["wall_s"] for r in rows)),
        "steps": total("steps"),
    }
