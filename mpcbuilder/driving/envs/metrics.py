"""Episode metrics (paper Section V-B), one definition for every method.

**Executed lane change.** The ego is *settled* in lane ``L`` at a step when
``|y - y_L| <= 0.5`` m. An executed lane change is a change of the settled lane, ``L → L'``;
its *window* runs from the last step settled in ``L`` to the first step settled in ``L'``.
A crossing that returns to ``L`` before settling elsewhere is an aborted lane change, and
not counted.

**Unfinished lane change.** An episode that ends in a collision or off the road while the
ego, last settled in ``L``, is not settled in any lane, and is headed for another lane
``L'``, ends with a lane change that counts (``completed: False``) and is unsafe whatever
its gaps were: a crash before settling must not drop out of the safe-lane-change
denominator. ``L'`` is the controller's target lane of the last step (the builder's task
lane; highway-env's target lane for the PID baseline) when it differs from ``L``, else the
lane whose centre is closest to the ego when that is not ``L`` (it has crossed the line).
Its window runs from the last step settled in ``L`` to the last recorded state. An episode
cut short by its step limit mid-manoeuvre ends with no unfinished lane change.

**Safe lane change.** A completed lane change whose bumper gaps to the leader and to the
follower in the target lane stay at least ``d_safe^acc - 5 m = 5 m`` over the whole
window: the minimum over the window is the number compared. The same ground-truth
definition applies to the MPC methods and to the PID baseline.

**Lane membership.** The metric's definition, for every gap it reads, is
:func:`mpcbuilder.driving.envs.gaps.lane_gaps`: a car belongs to a lane when its body
overlaps it (``|y_car - y_L| <= 3`` m for 4 m lanes and 2 m wide cars, so a car straddling
a line is in both lanes; highway-env's own ``neighbour_vehicles`` test), gaps are
longitudinal, centre distance minus 5 m. It is the conservative choice of the two: a car
half across the line counts as a neighbour on both sides. The controller's assigner uses
the nearest lane centre instead (``|y_car - y_L| <= 2`` m, one lane per car:
:func:`~mpcbuilder.driving.envs.gaps.nearest_centre_gaps`). Where they differ it shows in
the ``membership_*`` counts of :func:`summarize` and in each event's ``min_gap_nearest``.

**Near misses.** To the own lane's leader (``min_front_gap_m``, ``min_ttc_s``), and between
the ego's body and any car's, blind to lanes (``min_clearance_m``, ``min_ttc_path_s``,
:func:`clearance_near_misses`): an evasion across a line meets the cars it swerves
towards, which the own lane's figures do not see.
"""

from __future__ import annotations

import collections
import math
from typing import Any

import numpy as np

from mpcbuilder.driving.commands import Command
from mpcbuilder.driving.envs.episode import EpisodeLog
from mpcbuilder.driving.envs.gaps import SAFE_LANE_CHANGE_GAP

#: How close to a lane centre the ego must be to count as settled in it [m].
SETTLED = 0.5


def lane_change_events(log: EpisodeLog, lane_centers: np.ndarray) -> list[dict[str, Any]]:
    """Executed lane changes, the unfinished one included, with window and minimum gap.

    Each event: ``from``, ``to``, ``start_step``, ``end_step``, ``duration_s``,
    ``min_gap`` (the metric's membership), ``min_gap_nearest`` (the controller's, None in
    logs without it), ``completed``, ``ended`` (None, or ``"collision"`` / ``"offroad"``
    for an unfinished lane change) and ``safe``.
    """
    arr = log.arrays()
    y = arr["ego"][:, 1]
    centers = np.asarray(lane_centers, float)
    dist = np.abs(y[:, None] - centers[None, :])
    settled = np.where(dist.min(axis=1) <= SETTLED, dist.argmin(axis=1), -1)
    events = []
    last_lane, last_step = None, None
    for k, lane in enumerate(settled):
        if lane < 0:
            continue
        if last_lane is not None and lane != last_lane:
            events.append(_event(log, arr, int(last_lane), int(lane), int(last_step), k, None))
        last_lane, last_step = lane, k
    end = len(y) - 1
    if (log.crashed or log.offroad) and last_lane is not None and settled[end] < 0:
        target = _unfinished_target(arr, int(last_lane), dist[end], len(centers))
        if target is not None:
            ended = "collision" if log.crashed else "offroad"
            events.append(_event(log, arr, int(last_lane), target, int(last_step), end, ended))
    return events


def _unfinished_target(arr: dict, origin: int, dist_now: np.ndarray, n_lanes: int) -> int | None:
    """Where an unfinished lane change was headed (see the module docstring), or None."""
    if arr["task_lane"].size:
        task = int(arr["task_lane"][-1])
        if task != origin and 0 <= task < n_lanes:
            return task
    nearest = int(np.argmin(dist_now))
    return nearest if nearest != origin else None


def _event(log, arr, origin: int, target: int, start: int, end: int, ended) -> dict[str, Any]:
    lo, hi = sorted((origin, target))
    lanes = [i for i in range(lo, hi + 1) if i != origin]

    def window_min(gaps: np.ndarray) -> float:
        window = gaps[start : end + 1][:, lanes, :]
        return float(np.min(window)) if window.size else math.inf

    min_gap = window_min(arr["gaps"])
    nearest = arr["gaps_nearest"]
    completed = ended is None
    return {
        "from": origin,
        "to": target,
        "start_step": start,
        "end_step": int(end),
        "duration_s": (end - start) * log.dt,
        "min_gap": min_gap,
        "min_gap_nearest": window_min(nearest) if nearest.shape == arr["gaps"].shape else None,
        "completed": completed,
        "ended": ended,
        "safe": bool(completed and min_gap >= SAFE_LANE_CHANGE_GAP),
    }


def _same_gaps(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal gaps (``inf`` equal to ``inf``: no such vehicle by either definition)."""
    return bool(np.all(np.isclose(a, b, rtol=0.0, atol=1e-9)))


def membership_disagreements(
    log: EpisodeLog, events: list[dict[str, Any]], decisions: list
) -> dict[str, int | None]:
    """Where the controller's lane membership (nearest centre) and the metric's (body
    overlap) disagree about the target lane's leader or follower gap.

    Returns (None each for a log without :attr:`EpisodeLog.gaps_nearest`):
      membership_differs_steps: steps inside lane-change windows where the gaps of the
        event's target lane differ between the two definitions (a step shared by two
        windows counts once).
      membership_differs_decisions: new lane-change decisions whose target lane's gaps
        differ at the moment of decision.
      membership_verdict_differs_decisions: of those, the ones where the verdict differs
        too (unsafe, a gap below 5 m, by one definition and not by the other).
    """
    arr = log.arrays()
    gaps, nearest = arr["gaps"], arr["gaps_nearest"]
    keys = (
        "membership_differs_steps",
        "membership_differs_decisions",
        "membership_verdict_differs_decisions",
    )
    if nearest.shape != gaps.shape or not gaps.size:
        return dict.fromkeys(keys)
    steps = set()
    for e in events:
        lo, hi = sorted((e["from"], e["to"]))
        lanes = [i for i in range(lo, hi + 1) if i != e["from"]]
        for k in range(e["start_step"], e["end_step"] + 1):
            if not _same_gaps(gaps[k, lanes], nearest[k, lanes]):
                steps.add(k)
    differ = verdict = 0
    for d in decisions:
        if d.relative_to is None:
            continue
        lane = d.relative_to + Command(d.command).lane_offset
        if not 0 <= lane < gaps.shape[1]:
            continue  # off the road: unsafe by either definition
        a, b = gaps[d.step, lane], nearest[d.step, lane]
        if not _same_gaps(a, b):
            differ += 1
            verdict += bool(a.min() < SAFE_LANE_CHANGE_GAP) != bool(b.min() < SAFE_LANE_CHANGE_GAP)
    return dict(zip(keys, (len(steps), differ, verdict), strict=True))


def idle_in_lane_change(log: EpisodeLog, lane_centers: np.ndarray) -> dict[str, Any]:
    """IDLE decisions made while a lane change was in progress, and what followed.

    The builder resolves such an IDLE as "keep the target lane", which drops LaneChange's
    gap constraints and the abort path for the rest of the manoeuvre, or with
    ``MPCBuilder(idle_continues=True)`` continues the lane change with both. For each one,
    the rest of the manoeuvre runs from the decision to the first state settled in its
    target lane (:attr:`DecisionRecord.relative_to`), or to the first state reached under
    a task for another lane (the lane change aborted, or reversed by the planner), or to
    the episode's end if neither happens.

    Returns:
      idle_in_lane_change: how many.
      idle_in_lane_change_unsafe: how many were followed, within the manoeuvre, by a
        target-lane bumper gap below 5 m, or by a collision or off-road that ended it.
      idle_in_lane_change_min_gap_m: the smallest target-lane bumper gap over those
        manoeuvre remainders (``inf`` when there were none).
    """
    arr = log.arrays()
    y, gaps, task_lane = arr["ego"][:, 1], arr["gaps"], arr["task_lane"]
    centers = np.asarray(lane_centers, float)
    unsafe, min_gap = 0, math.inf
    idle = [d for d in log.decisions if d.idle_in_lane_change and d.relative_to is not None]
    for d in idle:
        lane, k = d.relative_to, d.step
        there = np.flatnonzero(np.abs(y[k:] - centers[lane]) <= SETTLED)
        # task_lane[j] is the task after step j's decision, so the state j reached under the
        # manoeuvre is its last when step j's task is for another lane
        left = k + 1 + np.flatnonzero(task_lane[k + 1 :] != lane)
        ends = [k + int(there[0])] if there.size else []
        ends += [int(left[0])] if left.size else []
        end = min(ends) if ends else len(y) - 1
        gap = float(np.min(gaps[k : end + 1, lane, :]))
        min_gap = min(min_gap, gap)
        ended_badly = not ends and (log.crashed or log.offroad)
        unsafe += bool(gap < SAFE_LANE_CHANGE_GAP or ended_badly)
    return {
        "idle_in_lane_change": len(idle),
        "idle_in_lane_change_unsafe": unsafe,
        "idle_in_lane_change_min_gap_m": min_gap,
    }


def latency_percentiles_ms(x: np.ndarray) -> dict[str, float]:
    """p50 / p90 / p99 / max of latencies given in seconds, in milliseconds."""
    x = np.asarray(x, float)
    if x.size == 0:
        return {}
    p = np.percentile(x * 1e3, [50, 90, 99])
    return {"p50": float(p[0]), "p90": float(p[1]), "p99": float(p[2]), "max": float(x.max() * 1e3)}


def _min_where(values: np.ndarray, mask: np.ndarray) -> float:
    """The smallest value where ``mask`` holds (``inf`` where it never does). The scene is
    recorded once more than the steps (the final one), so the arrays may differ by one."""
    n = min(len(values), len(mask))
    picked = values[:n][mask[:n]]
    return float(np.min(picked)) if picked.size else math.inf


def clearance_near_misses(log: EpisodeLog) -> dict[str, float | None]:
    """Closest approaches of the ego's body to any car's, blind to lanes
    (:func:`~mpcbuilder.driving.envs.clearance.body_clearance` of every recorded scene).

    Returns (None each for a log without :attr:`EpisodeLog.clearance`):
      min_clearance_m: the smallest distance between the ego's body and a car's [m] over
        the whole episode (negative: the bounding boxes overlapped; ``inf``: no car).
      min_ttc_path_s: the smallest time-to-collision of a car in the ego's path, ahead or
        behind [s] (``inf``: none ever closing).
      min_clearance_iocp_m: ``min_clearance_m`` over the iOCP's steps only.
    """
    arr = log.arrays()
    c = arr["clearance"]
    if len(c) != len(arr["ego"]) or not len(c):
        return dict.fromkeys(CLEARANCE_NEAR_MISS)
    return {
        "min_clearance_m": float(np.min(c[:, 0])),
        "min_ttc_path_s": float(np.min(c[:, 1])),
        "min_clearance_iocp_m": _min_where(c[:, 0], arr["status"] == 1),
    }


#: The keys of :func:`clearance_near_misses`.
CLEARANCE_NEAR_MISS = ("min_clearance_m", "min_ttc_path_s", "min_clearance_iocp_m")


def summarize(log: EpisodeLog, lane_centers: np.ndarray, n_steps: int) -> dict[str, Any]:
    """Per-episode metrics as a JSON-ready dict.

    Args:
      log: the episode.
      lane_centers: the road's lane centres (y of each lane).
      n_steps: the scenario's full length in steps (success needs all of them).

    Among the keys: ``lane_changes_executed`` counts the unfinished lane change too, of
    which ``lane_changes_unfinished`` says how many (0 or 1); ``membership_*`` (see
    :func:`membership_disagreements`) and ``idle_in_lane_change*`` (see
    :func:`idle_in_lane_change`) make the controller's choices visible where the metric's
    definitions differ from them. ``min_front_gap_iocp_m`` and ``min_ttc_iocp_s`` are the
    own-lane near-miss figures over the iOCP's steps only (``inf`` without any); the
    ``*clearance*`` and ``min_ttc_path_s`` ones (:func:`clearance_near_misses`) any car.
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
        "lane_changes_unfinished": sum(not e["completed"] for e in events),
        "safe_lane_changes": sum(e["safe"] for e in events),
        **membership_disagreements(log, events, lc_decisions),
        **idle_in_lane_change(log, lane_centers),
        "assisted": int(stats.get("assisted", 0)),
        "rejected": int(stats.get("rejected", 0)),
        "refused": int(stats.get("refused", 0)),
        "aborted": int(stats.get("aborted", 0)),
        "lesser_evil": int(stats.get("lesser_evil", 0)),
        "abort_declined": int(stats.get("abort_declined", 0)),
        "min_front_gap_m": float(np.min(own_front)) if own_front.size else math.inf,
        "min_ttc_s": float(np.min(arr["ttc"])) if arr["ttc"].size else math.inf,
        # near misses while MPC Builder's iOCP steers (status 1), own lane's leader
        "min_front_gap_iocp_m": _min_where(own_front, arr["status"] == 1),
        "min_ttc_iocp_s": _min_where(arr["ttc"], arr["status"] == 1),
        **clearance_near_misses(log),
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
