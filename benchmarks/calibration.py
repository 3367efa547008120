"""Measure how often a planner's lane-change decisions are unsafe at the moment of decision.

Not MPC Builder: a cheap stand-in loop for calibrating the offline planner
(:class:`planner.hurried.HurriedDriverPlanner`) before the real closed loop exists. The ego
is driven in the continuous :class:`~mpcbuilder.driving.envs.highway.HighwayAdapter` by
:class:`SimpleDriver` (an IDM speed rule and highway-env's own lane-change steering law), and
lane-change decisions go through :func:`measure_unsafe_fraction`'s rough emulation of the
MPC Switcher (Algorithm 2 with a crude iOCP): a decision that is unsafe now waits up to
``max_assist`` steps while the ego's speed is nudged to open the gap, then is executed
(feedback FEASIBLE) or dropped (feedback REJECTED).

Run ``python -m benchmarks.calibration`` to print the table the planner's defaults come
from.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable

import numpy as np

from mpcbuilder.driving.commands import Command
from mpcbuilder.driving.envs.gaps import (
    SAFE_LANE_CHANGE_GAP,
    lane_gaps,
    lane_members,
    unsafe_at_decision,
)
from mpcbuilder.driving.envs.highway import HighwayAdapter, HighwayConfig
from mpcbuilder.driving.feedback import Feedback, SwitchStatus
from mpcbuilder.driving.scene import VEHICLE_LENGTH, Observation

__all__ = ["CalibrationResult", "SimpleDriver", "measure_unsafe_fraction"]


@dataclasses.dataclass(frozen=True)
class SimpleDriver:
    """IDM longitudinal control plus highway-env's lane-change steering, as ``(a, delta)``.

    The leader is the nearest car ahead in the target lane and, while changing lanes, in the
    lane the ego is leaving; IDM uses the bumper gap. Steering is ``ControlledVehicle.
    steering_control`` (lateral P 1/0.6 s, heading P 1/0.2 s) on the target lane's centre.

    Attributes:
      v0: desired speed [m/s].
      time_headway: IDM T [s].
      s0: IDM jam distance (bumper) [m].
      a_max: IDM maximum acceleration [m/s^2].
      b: IDM comfortable deceleration [m/s^2].
      a_limit: clip of the output acceleration [m/s^2].
      seek_accel: speed nudge while waiting for a gap [m/s^2].
      delta_limit: clip of the output steering [rad].
    """

    v0: float = 30.0
    time_headway: float = 1.0
    s0: float = 3.0
    a_max: float = 3.0
    b: float = 4.0
    a_limit: float = 5.0
    seek_accel: float = 2.0
    delta_limit: float = math.pi / 4

    def control(
        self, obs: Observation, target_lane: int, seek_lane: int | None = None
    ) -> tuple[float, float]:
        """The control that drives towards ``target_lane``'s centre at the IDM speed.

        With ``seek_lane`` (a lane change waiting for its gap) the speed is nudged to open
        it, like the iOCP does: brake gently while the leader there is too close, speed up
        (within the own lane's IDM) while the follower there is.
        """
        x, y, theta, v = obs.ego
        a = self._idm(obs, target_lane)
        current = obs.ego_lane
        if current != target_lane:
            a = min(a, self._idm(obs, current))
        if seek_lane is not None:
            gaps = lane_gaps(obs, seek_lane)
            if gaps.front_gap < SAFE_LANE_CHANGE_GAP:
                a = min(a, -self.seek_accel)
            elif gaps.rear_gap < SAFE_LANE_CHANGE_GAP:
                a = min(max(a, self.seek_accel), self._idm(obs, current))
        lat_err = y - obs.lane_centers[target_lane]
        v_safe = max(v, 1.0)
        heading_ref = float(np.clip(np.arcsin(np.clip(-lat_err / 0.6 / v_safe, -1, 1)), -1, 1))
        heading_ref = float(np.clip(heading_ref, -math.pi / 4, math.pi / 4))
        err = (heading_ref - theta + math.pi) % (2 * math.pi) - math.pi
        rate = err / 0.2
        slip = np.arcsin(np.clip(VEHICLE_LENGTH / 2 / v_safe * rate, -1, 1))
        delta = float(np.arctan(2 * np.tan(slip)))
        a = float(np.clip(a, -self.a_limit, self.a_limit))
        return a, float(np.clip(delta, -self.delta_limit, self.delta_limit))

    def _idm(self, obs: Observation, lane: int) -> float:
        v = obs.ego[3]
        free = self.a_max * (1 - (max(v, 0.0) / self.v0) ** 4)
        members = lane_members(obs, lane)
        ahead = members[members[:, 0] > obs.ego[0]]
        if len(ahead) == 0:
            return free
        leader = ahead[np.argmin(ahead[:, 0])]
        gap = max(leader[0] - obs.ego[0] - VEHICLE_LENGTH, 0.1)
        dv = v - leader[2]
        s_star = self.s0 + max(
            0.0, v * self.time_headway + v * dv / (2 * math.sqrt(self.a_max * self.b))
        )
        return free - self.a_max * (s_star / gap) ** 2


@dataclasses.dataclass(frozen=True)
class CalibrationResult:
    """Counts from :func:`measure_unsafe_fraction`.

    Attributes:
      episodes: episodes run.
      decisions: planning steps.
      lane_change_decisions: lane-change commands issued (repeats excluded).
      unsafe_decisions: of those, unsafe at decision (:func:`unsafe_at_decision`).
      executed: lane changes started.
      rejected: lane changes dropped after ``max_assist`` steps.
      crashes: episodes that ended in a collision.
      steps: control steps simulated.
      gap_draws: too-small gaps the planner met and drew its recklessness for (from
        ``Decision.info["gap_draws"]``, 0 for planners that do not report it).
      recklessness: the planner's recklessness (from ``Decision.info``), nan if unknown.
    """

    episodes: int
    decisions: int
    lane_change_decisions: int
    unsafe_decisions: int
    executed: int
    rejected: int
    crashes: int
    steps: int
    gap_draws: int = 0
    recklessness: float = math.nan

    @property
    def unsafe_fraction(self) -> float:
        """Unsafe lane-change decisions / all lane-change decisions (nan if none)."""
        if self.lane_change_decisions == 0:
            return math.nan
        return self.unsafe_decisions / self.lane_change_decisions

    def predicted_fraction(self, recklessness: float | None = None) -> float:
        """Unsafe fraction expected at ``recklessness`` from the draw counts (less noisy).

        Each too-small gap met turns into an unsafe decision with probability p, so the
        expected unsafe count is ``p * gap_draws`` against ``safe`` lane-change decisions:
        ``p D / (S + p D)``. Exact in expectation for the run's own p; for a nearby p it
        assumes the traffic the planner meets does not change much.
        """
        p = self.recklessness if recklessness is None else recklessness
        safe = self.lane_change_decisions - self.unsafe_decisions
        expected = p * self.gap_draws
        return expected / (safe + expected) if safe + expected > 0 else math.nan


def measure_unsafe_fraction(
    make_planner: Callable[[], object],
    seeds: Iterable[int],
    config: HighwayConfig | None = None,
    plan_every: int = 20,
    max_assist: int = 50,
    driver: SimpleDriver | None = None,
    duration: float | None = None,
) -> CalibrationResult:
    """Run a planner in the stand-in loop and count its unsafe lane-change decisions.

    Args:
      make_planner: builds a fresh planner (``reset(seed)`` / ``plan(obs, feedback)``).
      seeds: episode seeds (the planner is reset with the same seed).
      config: the scenario (default :class:`HighwayConfig()`; must be continuous).
      plan_every: control steps between planning steps, after any assist steps (20 = 1 Hz;
        the paper's loop uses 30).
      max_assist: steps an unsafe lane change waits for its gap before it is rejected.
      driver: the ego's controller (default :class:`SimpleDriver()`).
      duration: episode length [s] (default the config's).

    Returns:
      The pooled counts.
    """
    config = config or HighwayConfig()
    if duration is not None:
        config = dataclasses.replace(config, duration=duration)
    driver = driver or SimpleDriver()
    totals = dict.fromkeys(
        (
            "episodes",
            "decisions",
            "lane_change_decisions",
            "unsafe_decisions",
            "executed",
            "rejected",
            "crashes",
            "steps",
            "gap_draws",
        ),
        0,
    )
    recklessness = math.nan
    with HighwayAdapter(config) as env:
        for seed in seeds:
            planner = make_planner()
            planner.reset(seed)
            obs = env.reset(seed)
            lane = obs.ego_lane
            feedback: Feedback | None = None
            info = None
            totals["episodes"] += 1
            while not env.done:
                decision = planner.plan(obs, feedback)
                totals["decisions"] += 1
                totals["gap_draws"] += int(decision.info.get("gap_draws", 0))
                recklessness = float(decision.info.get("recklessness", recklessness))
                command = decision.command
                feedback = None
                pending: Command | None = None
                if command.is_lane_change and not decision.info.get("repeat", False):
                    totals["lane_change_decisions"] += 1
                    totals["unsafe_decisions"] += unsafe_at_decision(obs, command, lane)
                if command.is_lane_change:
                    target = lane + command.lane_offset
                    if not 0 <= target < obs.n_lanes:
                        feedback = Feedback(command, SwitchStatus.REJECTED)
                    elif lane_gaps(obs, target).is_safe():
                        lane = target
                        totals["executed"] += 1
                        feedback = Feedback(command, SwitchStatus.FEASIBLE)
                    else:
                        pending = command
                assist = 0
                while pending is not None and not env.done:
                    seek = lane + pending.lane_offset
                    obs, info = env.step(*driver.control(obs, lane, seek_lane=seek))
                    assist += 1
                    if lane_gaps(obs, lane + pending.lane_offset).is_safe():
                        lane += pending.lane_offset
                        totals["executed"] += 1
                        feedback = Feedback(pending, SwitchStatus.FEASIBLE, iocp_steps=assist)
                        pending = None
                    elif assist >= max_assist:
                        totals["rejected"] += 1
                        feedback = Feedback(pending, SwitchStatus.REJECTED, iocp_steps=assist)
                        pending = None
                for _ in range(plan_every):
                    if env.done:
                        break
                    obs, info = env.step(*driver.control(obs, lane))
            totals["steps"] += env.steps
            totals["crashes"] += bool(info is not None and info.crashed)
    return CalibrationResult(**totals, recklessness=recklessness)


def _main() -> None:  # pragma: no cover - a measurement, run by hand
    import argparse
    import time

    from planner.hurried import HurriedDriverPlanner

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=16)
    parser.add_argument("--plan-every", type=int, default=20)
    parser.add_argument("--recklessness", type=float, nargs="+", default=[0.05, 1.0])
    args = parser.parse_args()
    for p in args.recklessness:
        t0 = time.perf_counter()
        res = measure_unsafe_fraction(
            lambda p=p: HurriedDriverPlanner(recklessness=p),
            range(args.seeds),
            plan_every=args.plan_every,
        )
        print(
            f"p={p:.2f} LC={res.lane_change_decisions} unsafe={res.unsafe_decisions} "
            f"frac={res.unsafe_fraction:.3f} executed={res.executed} rejected={res.rejected} "
            f"crashes={res.crashes}/{res.episodes} steps={res.steps} draws={res.gap_draws} "
            f"predicted={res.predicted_fraction():.3f} "
            f"({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":  # pragma: no cover
    _main()
