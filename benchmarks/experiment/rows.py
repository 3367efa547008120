"""A finished episode's JSONL row: its outcome fields from the log, then the spec's and the
worker's (the same for highway-env episodes and in-graph batches)."""

from __future__ import annotations

from typing import Any

from benchmarks.experiment.conditions import METHOD_NAMES, EpisodeSpec

__all__ = ["episode_outcome", "episode_row"]


def episode_outcome(log: Any, lane_centers: Any, n_steps: int) -> dict[str, Any]:
    """An episode log's outcome fields of its JSONL row (the metrics and the counts; the
    caller adds its timing fields)."""
    from mpcbuilder.driving.envs.metrics import summarize

    lc = [
        d
        for d in log.decisions
        if d.command in ("LANE_LEFT", "LANE_RIGHT") and not d.fallback and not d.continues
    ]
    return {
        **summarize(log, lane_centers, n_steps),
        "n_steps": n_steps,
        "dt": log.dt,
        "reckless_decisions": sum(bool(d.info.get("ignored_gap")) for d in lc),
        # too-small gaps the emulated planner drew its recklessness for, in every decision
        # (most end in a wait): reckless_decisions / gap_draws is its rate per opportunity
        "gap_draws": sum(int(d.info.get("gap_draws", 0)) for d in log.decisions),
        "builder_stats": dict(log.builder_stats),
    }


def episode_row(
    spec: EpisodeSpec,
    outcome: dict[str, Any],
    setup_s: float,
    worker: str,
    backend: str,
    code: str,
) -> dict[str, Any]:
    """The JSONL row of a finished episode (see :mod:`~benchmarks.experiment.records`)."""
    return {
        "key": spec.key,
        "condition": spec.condition,
        "method_name": METHOD_NAMES[spec.method],
        **outcome,
        "seed": spec.seed,
        "method": spec.method,
        "max_steps": spec.max_steps,
        "planner": spec.planner,
        "builder": spec.builder,
        "setup_s": setup_s,
        "worker": worker,
        "backend": backend,
        "code": code,
    }
