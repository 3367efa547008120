"""One closed-loop episode: planner → (MPC Builder | direct MPC | PID) → highway-env.

The three methods of the paper's Section V-B share this loop, the planner interface and
the metrics, so they can only differ in what they are meant to differ in:

* ``"mpcbuilder"`` (LVLM-MPCBuilder): feasibility check, iOCP assistance, rejection, and
  feedback to the planner. After each plan the MPC runs the iOCP steps plus
  ``control_steps_per_plan`` (30) further steps before the next plan.
* ``"direct"`` (LVLM2MPC): the same commanded OCP solved directly; no check, no iOCP, no
  feedback. Same planning cadence (30 control steps).
* ``"pid"`` (LVLM2PID): highway-env's own controller (``DiscreteMetaAction``), a plan
  every ``pid_plan_period`` seconds (1 s), no feedback. The meta-action is sent at the
  planning step and IDLE (which changes nothing) at the other 20 Hz steps, so the PID
  episode is recorded at the same 20 Hz as the MPC ones.

The simulation is synchronous, as in the paper: it waits for the planner.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from mpcbuilder.driving.commands import MPC_COMMANDS, Command
from mpcbuilder.driving.envs.clearance import body_clearance
from mpcbuilder.driving.envs.gaps import lane_gaps, nearest_centre_gaps, unsafe_at_decision
from mpcbuilder.driving.envs.highway import HighwayAdapter, StepInfo
from mpcbuilder.driving.feedback import SwitchStatus
from mpcbuilder.driving.scene import Observation
from mpcbuilder.driving.step_report import LANE_REACHED

METHODS = ("mpcbuilder", "direct", "pid")
_STATUS_CODE = {status: code for code, status in enumerate(SwitchStatus)}  # its order


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """How the loop runs.

    Attributes:
      method: ``"mpcbuilder"``, ``"direct"`` or ``"pid"``.
      control_steps_per_plan: MPC steps after the iOCP steps before the next plan (30).
      pid_plan_period: seconds between plans of the PID baseline (1.0).
      max_steps: stop after this many control steps (None: the scenario's full length).
      image_for_planner: render the BEV frame into the planner's observation.
      feasibility_menu: before each decision, MPC Builder checks every command the
        planner may give and passes the verdicts to ``planner.plan(obs, feedback,
        menu=...)`` (beyond the paper, opt-in; ``"mpcbuilder"`` only; the planner must
        take ``menu``).
      noise_key: the MPC builder's MPPI noise key (None: the episode's seed, 0 without
        one). An episode's outcome may hang on MPPI's draw where no sample is feasible;
        other keys drive the same scene with other noise streams
        (``benchmarks/noise_streams.py``).
    """

    method: str = "mpcbuilder"
    control_steps_per_plan: int = 30
    pid_plan_period: float = 1.0
    max_steps: int | None = None
    image_for_planner: bool = False
    feasibility_menu: bool = False
    noise_key: int | None = None

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.feasibility_menu and self.method != "mpcbuilder":
            raise ValueError("the feasibility menu is MPC Builder's: method 'mpcbuilder' only")


@dataclasses.dataclass
class DecisionRecord:
    """One planning step.

    Attributes:
      unsafe_at_decision: a new lane-change decision (neither a fallback nor a
        continuation) whose target lane, ``relative_to + offset``, is off the road or has
        a bumper gap below 5 m in this step's observation
        (:func:`~mpcbuilder.driving.envs.gaps.unsafe_at_decision`).
      continues: the command repeats the lane change in progress and the controller
        continues it: for the MPC methods :meth:`mpcbuilder.driving.MPCBuilder.continues`; for
        the PID baseline, a repeat that highway-env's controller ignores because the next
        lane is off the road (a repeat with a lane beyond is, in highway-env, a new lane
        change one lane further). Not a new lane-change decision, and not scored as one.
      relative_to: the lane the command was resolved against: the builder's committed
        lane (the target lane while a lane change is under way), highway-env's target
        lane for the PID baseline. None in logs written before it was recorded.
      idle_in_lane_change: IDLE (not a fallback) while a lane change was in progress: the
        builder resolves it as "keep the target lane", which drops LaneChange's gap
        constraints and the abort path for the rest of the manoeuvre. Recorded so the
        metrics can count it and what followed (MPC methods; False for PID, whose IDLE
        keeps highway-env's lane change as it is).
    """

    step: int
    time: float
    command: str
    rationale: str
    fallback: bool
    unsafe_at_decision: bool
    latency_s: float
    info: dict[str, Any]
    continues: bool = False
    relative_to: int | None = None
    idle_in_lane_change: bool = False


@dataclasses.dataclass
class EpisodeLog:
    """Everything recorded in one episode (per-step arrays at the control rate)."""

    seed: int | None
    method: str
    dt: float
    t: list[float] = dataclasses.field(default_factory=list)
    ego: list[np.ndarray] = dataclasses.field(default_factory=list)  # (x, y, theta, v)
    u: list[np.ndarray] = dataclasses.field(default_factory=list)  # applied (a, delta)
    lane: list[int] = dataclasses.field(default_factory=list)
    task_lane: list[int] = dataclasses.field(default_factory=list)
    command: list[str] = dataclasses.field(default_factory=list)
    status: list[int] = dataclasses.field(
        default_factory=list
    )  # 0 feasible, 1 assisted, 2 rejected
    gaps: list[np.ndarray] = dataclasses.field(default_factory=list)  # (lanes, 2) front/rear
    # The same gaps by the controller's lane membership (nearest lane centre), where it
    # differs from the metric's (body overlap): see mpcbuilder.driving.envs.gaps.
    gaps_nearest: list[np.ndarray] = dataclasses.field(default_factory=list)
    ttc: list[float] = dataclasses.field(default_factory=list)
    # (distance, ttc) between the ego's body and the nearest car's: envs.clearance
    clearance: list[np.ndarray] = dataclasses.field(default_factory=list)
    latency_s: list[float] = dataclasses.field(default_factory=list)
    decisions: list[DecisionRecord] = dataclasses.field(default_factory=list)
    crashed: bool = False
    offroad: bool = False
    builder_stats: dict[str, int] = dataclasses.field(default_factory=dict)
    wall_s: float = 0.0

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-step records as NumPy arrays."""
        return {
            "t": np.asarray(self.t),
            "ego": np.asarray(self.ego).reshape(-1, 4),
            "u": np.asarray(self.u).reshape(-1, 2),
            "lane": np.asarray(self.lane, int),
            "task_lane": np.asarray(self.task_lane, int),
            "status": np.asarray(self.status, int),
            "gaps": np.asarray(self.gaps),
            "gaps_nearest": np.asarray(self.gaps_nearest),
            "ttc": np.asarray(self.ttc),
            "clearance": np.asarray(self.clearance).reshape(-1, 2),
            "latency_s": np.asarray(self.latency_s),
        }


StepHook = Callable[[HighwayAdapter, Observation, Any, EpisodeLog], None]


def run_episode(
    adapter: HighwayAdapter,
    planner: Any,
    builder: Any = None,
    config: LoopConfig | None = None,
    seed: int | None = None,
    on_step: StepHook | None = None,
    progress: Callable[[int], None] | None = None,
) -> EpisodeLog:
    """Run one episode and record it.

    Args:
      adapter: the highway scenario (discrete mode for ``"pid"``, continuous otherwise).
      planner: any :class:`planner.base.Planner`.
      builder: an :class:`~mpcbuilder.driving.MPCBuilder` for the MPC methods (its
        ``use_switcher`` must match the method), None for ``"pid"``.
      config: loop settings.
      seed: the episode seed (scene, planner and solver).
      on_step: called after every control step with ``(adapter, obs, report, log)``
        (``report`` is the builder's StepReport, None for PID) — e.g. to render frames.
      progress: called with the number of steps done after every step.

    Returns:
      The :class:`EpisodeLog`.
    """
    cfg = config if config is not None else LoopConfig()
    _check_setup(adapter, builder, cfg, planner)
    t0 = time.perf_counter()
    obs = adapter.reset(seed)
    planner.reset(seed)
    log = EpisodeLog(seed=adapter.seed, method=cfg.method, dt=adapter.dt)
    if builder is not None:
        key = cfg.noise_key if cfg.noise_key is not None else seed
        builder.reset(obs, key=0 if key is None else int(key))
    n_steps = adapter.n_steps if cfg.max_steps is None else min(cfg.max_steps, adapter.n_steps)
    plan_every = max(1, round(cfg.pid_plan_period / adapter.dt))
    since_plan = None  # control steps since the last plan that were not iOCP steps
    command = Command.IDLE
    for k in range(n_steps):
        if cfg.method == "pid":
            plan_now = k % plan_every == 0
        else:
            plan_now = since_plan is None or since_plan >= cfg.control_steps_per_plan
        if plan_now:
            feedback = builder.feedback() if cfg.method == "mpcbuilder" else None
            seen = adapter.observe(image=True) if cfg.image_for_planner else obs
            extra = {}
            if cfg.feasibility_menu:
                tm = time.perf_counter()
                extra["menu"] = builder.feasibility_menu(obs, _commands_of(planner))
                menu_s = time.perf_counter() - tm
            tp = time.perf_counter()
            decision = planner.plan(seen, feedback, **extra)
            latency = time.perf_counter() - tp
            command = decision.command
            # A decision is scored against the lane the controller resolves it against,
            # and a repeat the controller continues is no new decision.
            if builder is not None:
                relative_to = builder.task.lane
                continues = builder.continues(command, obs)
                idle_in_lc = command is Command.IDLE and builder.lane_change_in_progress(obs)
            else:  # PID: highway-env moves its own target lane
                relative_to = int(adapter.unwrapped.vehicle.target_lane_index[2])
                continues = _pid_continues(command, relative_to, obs)
                idle_in_lc = False
            # A fallback is no decision, and a repeated lane change is its continuation:
            # neither is scored as a new lane-change decision.
            new = not decision.fallback and not continues
            log.decisions.append(
                DecisionRecord(
                    step=k,
                    time=obs.time,
                    command=command.value,
                    rationale=decision.rationale,
                    fallback=decision.fallback,
                    unsafe_at_decision=new and unsafe_at_decision(obs, command, relative_to),
                    latency_s=latency,
                    info=dict(decision.info, **({"menu_s": menu_s} if extra else {})),
                    continues=continues,
                    relative_to=relative_to,
                    idle_in_lane_change=idle_in_lc and not decision.fallback,
                )
            )
            # A fallback ("keep the current task") is no new request: re-requesting a
            # finished LANE_LEFT would start another lane change.
            if builder is not None and not decision.fallback:
                builder.request(command, obs)
            since_plan = 0
        report = None
        if cfg.method == "pid":
            sent = command if plan_now else Command.IDLE
            tc = time.perf_counter()
            obs_next, info = adapter.step_command(sent)
            log.latency_s.append(time.perf_counter() - tc)
            applied = np.asarray(info.applied)
            status, task_lane = 0, int(adapter.unwrapped.vehicle.target_lane_index[2])
        else:
            u, report = builder.step(obs)
            obs_next, info = adapter.step(float(u[0]), float(u[1]))
            log.latency_s.append(report.latency_s)
            applied = u
            status, task_lane = _STATUS_CODE[report.status], report.task.lane
            since_plan += report.status is not SwitchStatus.ASSISTED
        _record(log, obs, applied, command, status, task_lane)
        obs = obs_next
        if on_step is not None:
            on_step(adapter, obs, report, log)
        if progress is not None:
            progress(k + 1)
        if _finished(log, info):
            break
    _record_scene(log, obs)
    if builder is not None:
        log.builder_stats = dataclasses.asdict(builder.stats)
    log.wall_s = time.perf_counter() - t0
    return log


def _pid_continues(command: Command, target: int, obs: Observation) -> bool:
    """A PID lane-change command that highway-env treats as "continue": a lane change to
    ``target`` is under way in the command's direction (the ego is not yet within
    ``LANE_REACHED`` of its centre, which lies on the command's side) and the lane beyond
    is off the road, so ``ControlledVehicle.act`` clips the new target lane back to
    ``target``."""
    if not command.is_lane_change:
        return False
    dy = float(obs.lane_centers[target] - obs.ego[1])
    under_way = abs(dy) >= LANE_REACHED and np.sign(dy) == command.lane_offset
    return under_way and not 0 <= target + command.lane_offset < obs.n_lanes


def _commands_of(planner: Any) -> tuple[Command, ...]:
    commands = getattr(planner, "commands", None)
    if commands is None:  # an AsyncPlanner wraps the one that has them
        commands = getattr(getattr(planner, "planner", None), "commands", None)
    return tuple(commands) if commands is not None else MPC_COMMANDS


def _check_setup(adapter: HighwayAdapter, builder: Any, cfg: LoopConfig, planner: Any) -> None:
    if cfg.feasibility_menu:
        import inspect

        if "menu" not in inspect.signature(planner.plan).parameters:
            raise TypeError(
                f"{type(planner).__name__}.plan takes no menu: the feasibility menu needs "
                "a planner whose plan(observation, feedback, menu=None) reads it"
            )
    discrete = adapter.config.discrete
    if cfg.method == "pid":
        if not discrete:
            raise ValueError("method 'pid' needs HighwayConfig(discrete=True)")
        if builder is not None:
            raise ValueError("method 'pid' takes no MPC builder")
        return
    if discrete:
        raise ValueError(f"method {cfg.method!r} needs the continuous-action scenario")
    if builder is None:
        raise ValueError(f"method {cfg.method!r} needs an MPCBuilder")
    if builder.use_switcher != (cfg.method == "mpcbuilder"):
        raise ValueError(
            f"method {cfg.method!r} needs MPCBuilder(use_switcher={cfg.method == 'mpcbuilder'})"
        )


def _record(log: EpisodeLog, obs: Observation, u, command: Command, status: int, lane: int):
    log.u.append(np.asarray(u, float).copy())
    log.task_lane.append(lane)
    log.command.append(command.value)
    log.status.append(status)
    _record_scene(log, obs)


def _record_scene(log: EpisodeLog, obs: Observation) -> None:
    """Time, ego, lane and the gaps in every lane (also for the state after the last step,
    so that distances and lane changes include it)."""
    log.t.append(obs.time)
    log.ego.append(obs.ego.copy())
    log.lane.append(obs.ego_lane)
    gaps = [lane_gaps(obs, i) for i in range(obs.n_lanes)]
    log.gaps.append(np.array([[g.front_gap, g.rear_gap] for g in gaps]))
    log.gaps_nearest.append(np.array([nearest_centre_gaps(obs, i) for i in range(obs.n_lanes)]))
    log.ttc.append(gaps[obs.ego_lane].ttc_front)
    log.clearance.append(np.array(body_clearance(obs)))


def _finished(log: EpisodeLog, info: StepInfo) -> bool:
    log.crashed = log.crashed or info.crashed
    log.offroad = log.offroad or info.offroad
    return info.done
