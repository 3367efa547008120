"""Episode metrics (paper Section V-B), one definition for every method.

**Executed lane change.** The ego is *settled* in lane ``L`` at a step when
``|y - y_L| <= 0.5`` m. An executed lane change is a change of the settled lane, ``L → L'``;
its *window* runs from the last step settled in ``L`` to the first step settled in ``L'``.
A crossing that returns to ``L`` before settling elsewhere is an aborted lane change.

**Safe lane change.** Over the whole window, the bumper gaps to the leader and to the
follower in the target lane (:func:`mpcbuilder.driving.envs.gaps.lane_gaps`: a car belongs to the
lane when its body overlaps it, gaps are longitudinal, centre distance minus 5 m) stay at
least ``d_safe^acc - 5 m = 5 m``: the minimum over the window is the number compared.
The same ground-truth definition applies to the MPC methods and to the PID baseline.
"""

from __future__ import annotations

import collections
import math
from typing import Any

import numpy as np

from mpcbuilder.driving.envs.episode import EpisodeLog
from mpcbuilder.driving.envs.gaps import SAFE_LANE_CHANGE_GAP

#: How close to a lane centre the ego must be to count as settled in it [m].
SETTLED = 0.5


def lane_change_events(log: EpisodeLog, lane_centers: np.ndarray) -> list[dict[str, Any]]:
    """Executed lane changes with their window and minimum target-lane gap."""
    arr = log.arrays()
    y = arr["ego"][:, 1]
    gaps = arr["gaps"]
    dist = np.abs(y[:, None] - np.asarray(lane_centers)[None, :])
    settled = np.where(dist.min(axis=1) <= SETTLED, dist.argmin(axis=1), -1)
    events = []
    last_lane, last_step = None, None
    for k, lane in enumerate(settled):
        if lane < 0:
            continue
        if last_lane is not None and lane != last_lane:
            lo, hi = sorted((int(last_lane), int(lane)))
            lanes = [i for i in range(lo, hi + 1) if i != last_lane]
            window = gaps[last_step : k + 1][:, lanes, :]
            min_gap = float(np.min(window)) if window.size else math.inf
            events.append(
                {
                    "from": int(last_lane),
                    "to": int(lane),
                    "start_step": int(last_step),
                    "end_step": int(k),
                    "duration_s": (k - last_step) * log.dt,
                    "min_gap": min_gap,
                    "safe": bool(min_gap >= SAFE_LANE_CHANGE_GAP),
                }
            )
        last_lane, last_step = lane, k
    return events


def latency_percentiles_ms(x: np.ndarray) -> dict[str, float]:
    """p50 / p90 / p99 / max of latencies given in seconds, in milliseconds."""
    x = np.asarray(x, float)
    if x.size == 0:
        return {}
    p = np.percentile(x * 1e3, [50, 90, 99])
    return {"p50": float(p[0]), "p90": float(p[1]), "p99": float(p[2]), "max": float(x.max() * 1e3)}


def summarize(log: EpisodeLog, lane_centers: np.ndarray, n_steps: int) -> dict[str, Any]:
    """Per-episode metrics as a JSON-ready dict.

    Args:
      log: the episode.
      lane_centers: the road's lane centres (y of each lane).
      n_steps: the scenario's full length in steps (success needs all of them).
    """
    arr = log.arrays()
    ego, u = arr["ego"], arr["u"]
    events = lane_change_events(log, lane_centers)
    # A fallback ("keep the current task") decides nothing, and a repeated lane change
    # continues the one in progress: neither is a lane-change decision.
    lc_decisions = [
        d
        for d in log.decisions
        if d.command in ("LANE_LEFT", "LANE_RIGHT") and not d.fallback and not d.continues
    ]
    commands = collections.Counter(d.command for d in log.decisions if not d.fallback)
    steps = len(log.u)
    own_front = arr["gaps"][np.arange(len(arr["lane"])), arr["lane"], 0]
    jerk = np.diff(u[:, 0]) / log.dt if len(u) > 1 else np.zeros(0)
    stats = log.builder_stats
    prompt_tokens = sum(d.info.get("prompt_tokens") or 0 for d in log.decisions)
    completion_tokens = sum(d.info.get("completion_tokens") or 0 for d in log.decisions)
    out = {
        "seed": log.seed,
        "method": log.method,
        "steps": steps,
        "sim_time_s": steps * log.dt,
        "success": bool(not log.crashed and not log.offroad and steps >= n_steps),
        "collision": bool(log.crashed),
        "offroad": bool(log.offroad),
        "travel_distance_m": float(ego[-1, 0] - ego[0, 0]),
        "mean_speed_mps": float(np.mean(ego[:, 3])),
        "planning_steps": len(log.decisions),
        "lane_change_decisions": len(lc_decisions),
        "unsafe_lane_change_decisions": sum(d.unsafe_at_decision for d in lc_decisions),
        "lane_change_continuations": sum(d.continues for d in log.decisions),
        "planner_fallbacks": sum(d.fallback for d in log.decisions),
        "planner_commands": dict(sorted(commands.items())),
        "planner_cached_tokens": int(sum(d.info.get("cached_tokens") or 0 for d in log.decisions)),
        "planner_prompt_tokens": int(prompt_tokens),
        "planner_completion_tokens": int(completion_tokens),
        "lane_changes_executed": len(events),
        "safe_lane_changes": sum(e["safe"] for e in events),
        "assisted": int(stats.get("assisted", 0)),
        "rejected": int(stats.get("rejected", 0)),
        "refused": int(stats.get("refused", 0)),
        "aborted": int(stats.get("aborted", 0)),
        "min_front_gap_m": float(np.min(own_front)) if own_front.size else math.inf,
        "min_ttc_s": float(np.min(arr["ttc"])) if arr["ttc"].size else math.inf,
        "rms_jerk_mps3": float(np.sqrt(np.mean(jerk**2))) if jerk.size else 0.0,
        "controller_latency_ms": latency_percentiles_ms(arr["latency_s"]),
        "planner_latency_ms": latency_percentiles_ms(
            np.array([d.latency_s for d in log.decisions])
        ),
        "menu_latency_ms": latency_percentiles_ms(
            np.array([d.info["menu_s"] for d in log.decisions if "menu_s" in d.info])
        ),
        "wall_s": log.wall_s,
        "lane_change_events": events,
    }
    return out


def jsonable(obj: Any) -> Any:
    """Plain JSON values: NumPy scalars to Python, non-finite floats to None.

    ``null`` then stands for ``inf`` in the gap and TTC fields, where "no such vehicle /
    not closing" is the only way to be infinite.
    """
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
