"""A batch of in-graph episodes read back as host :class:`EpisodeLog` values.

The program records what the host loop logs (:class:`~.loop.StepRecord`), so the metrics
are the host's (:func:`mpcbuilder.driving.envs.metrics.summarize`), one definition for
both engines: the gaps, the TTC and the lane-change decisions' verdicts are computed in
the program; the event logic (executed lane changes, their windows, the safe-lane-change
test) runs on the recorded arrays.
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

from mpcbuilder.driving.closed_loop.codes import command_of
from mpcbuilder.driving.closed_loop.tasks import STAT_NAMES
from mpcbuilder.driving.envs.episode import DecisionRecord, EpisodeLog

__all__ = ["episode_logs"]


def _host(tree: Any) -> Any:
    return jax.tree.map(np.asarray, tree)


def episode_logs(
    final: Any, records: Any, last: Any, seeds: Any, method: str, dt: float, wall_s: float = 0.0
) -> list[EpisodeLog | None]:
    """One :class:`EpisodeLog` per episode of :func:`~.loop.run_episodes`' output.

    Args:
      final, records, last: what :func:`~.loop.run_episodes` returned.
      seeds: the episodes' seeds.
      method: ``"mpcbuilder"`` or ``"direct"``.
      dt: control period [s].
      wall_s: the batch's wall time, shared out evenly.

    Returns:
      One log per seed, or None for an episode whose controller returned a non-finite
      control (the host adapter raises on one: the episode is not a result; the caller
      records it as failed).
    """
    final = _host(
        {k: getattr(final, k) for k in ("crashed", "offroad", "failed")}
        | {"stats": final.tasks.stats}
    )
    records, last = _host(records), _host(last)
    seeds = np.asarray(seeds)
    logs = []
    for i, seed in enumerate(seeds.tolist()):
        if bool(final["failed"][i]):
            logs.append(None)
            continue
        steps = int(records.alive[i].sum())
        r = _index(records, i, steps)
        log = EpisodeLog(seed=int(seed), method=method, dt=dt)
        scene = r.scene
        for k in range(steps):
            log.t.append(k * dt)
            log.ego.append(np.asarray(scene.ego[k], float))
            log.u.append(np.asarray(r.u[k], float))
            log.lane.append(int(scene.lane[k]))
            log.task_lane.append(int(r.task_lane[k]))
            log.command.append(command_of(r.command[k]).value)
            log.status.append(int(r.status[k]))
            log.gaps.append(np.asarray(scene.gaps[k], float))
            log.gaps_nearest.append(np.asarray(scene.gaps_nearest[k], float))
            log.ttc.append(float(scene.ttc[k]))
            log.clearance.append(np.asarray(scene.clearance[k], float))
            log.latency_s.append(wall_s / max(1, len(seeds) * steps))
            if r.planned[k]:
                log.decisions.append(_decision(r, k, dt))
        end = _index(last, i)
        log.t.append(steps * dt)
        log.ego.append(np.asarray(end.ego, float))
        log.lane.append(int(end.lane))
        log.gaps.append(np.asarray(end.gaps, float))
        log.gaps_nearest.append(np.asarray(end.gaps_nearest, float))
        log.ttc.append(float(end.ttc))
        log.clearance.append(np.asarray(end.clearance, float))
        log.crashed, log.offroad = bool(final["crashed"][i]), bool(final["offroad"][i])
        stats = final["stats"][i]
        log.builder_stats = {n: int(v) for n, v in zip(STAT_NAMES, stats, strict=True)}
        log.wall_s = wall_s / len(seeds)
        logs.append(log)
    return logs


def _index(tree: Any, i: int, steps: int | None = None) -> Any:
    if steps is None:
        return jax.tree.map(lambda x: x[i], tree)
    return jax.tree.map(lambda x: x[i, :steps], tree)


def _decision(r: Any, k: int, dt: float) -> DecisionRecord:
    command = command_of(r.command[k])
    info = {
        "emulated": True,
        "engine": "jax",
        "target_lane": int(r.target_lane[k]),
        "ignored_gap": bool(r.ignored_gap[k]),
        "repeat": bool(r.repeat[k]),
        "gap_draws": int(r.gap_draws[k]),
    }
    return DecisionRecord(
        step=k,
        time=k * dt,
        command=command.value,
        rationale="",
        fallback=False,
        unsafe_at_decision=bool(r.unsafe[k]),
        latency_s=0.0,
        info=info,
        continues=bool(r.continues[k]),
        relative_to=int(r.relative_to[k]),
        idle_in_lane_change=bool(r.idle_in_lane_change[k]),
    )
