"""The paper's closed loop as one program: planner → MPC Builder → traffic, ``lax.scan`` over
an episode's control steps and ``vmap`` over episodes.

One control step of :func:`episode_step` is the host loop's
(:func:`mpcbuilder.driving.envs.episode.run_episode`) for the MPC methods, in the same
order: the observation (:func:`~mpcbuilder.driving.batched.observe`), every
``control_steps_per_plan`` non-iOCP steps a plan and its request
(:func:`~.tasks.request`), the switcher's step (:func:`~.control.solve`) and the task
bookkeeping (:func:`~.tasks.advance`), the control clipped to highway-env's action box
and one traffic frame (:func:`mpcbuilder.driving.traffic.frame`), then the episode's end
(a crash, or the ego off the road). An episode that has ended keeps its last state; its
later steps are recorded as not ``alive``.

The planner is any object with the three pure functions of :class:`GraphPlanner`; the
offline planner's twin is :mod:`planner.hurried_jax`. What a step records
(:class:`StepRecord`) is what the host loop logs, so :mod:`~.logs` turns it into the host
:class:`~mpcbuilder.driving.envs.episode.EpisodeLog` and the host metrics apply unchanged.

Randomness: MPPI draws from the episode's own key, ``jax.random.key(seed)`` as the host
builder's ``reset(obs, key=seed)``, so an episode's samples do not depend on the batch it
runs in; the planner draws from ``jax.random.fold_in(key(seed), 1)``.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple, Protocol

import jax
import jax.numpy as jnp

from mpcbuilder._pytree import pytree_dataclass, static
from mpcbuilder.driving.batched import (
    body_clearance,
    lane_gaps,
    lane_of,
    nearest_centre_gaps,
    observe,
)
from mpcbuilder.driving.batched.gaps import unsafe_at_decision
from mpcbuilder.driving.closed_loop.codes import ASSISTED, IDLE, lane_offset
from mpcbuilder.driving.closed_loop.control import (
    Controller,
    initial_solver_state,
    solve,
    solve_batch,
)
from mpcbuilder.driving.closed_loop.tasks import (
    BuilderTasks,
    advance,
    continues,
    in_progress,
    initial_tasks,
    request,
)
from mpcbuilder.driving.traffic import Road, Scene, frame
from mpcbuilder.driving.traffic.scene import LENGTH

__all__ = [
    "Carry",
    "GraphPlanner",
    "LoopSettings",
    "SceneRecord",
    "StepRecord",
    "batch_step",
    "episode_step",
    "initial_carry",
    "loop_settings",
    "run_episodes",
    "scene_record",
]

Array = Any


class GraphPlanner(Protocol):
    """A planner that runs inside the program (pure functions of arrays).

    ``plan`` returns ``(command code, info, memory)``; ``info`` holds at least
    ``target_lane``, ``ignored_gap``, ``repeat`` and ``gap_draws``.
    """

    params: Any

    def initial_memory(self, n_lanes: int) -> Any: ...

    def plan(
        self,
        params,
        memory,
        gaps,
        ego_y,
        lane_centers,
        ego_lane,
        time,
        fb_valid,
        fb_command,
        fb_status,
        key,
    ) -> tuple[Array, dict[str, Array], Any]: ...


@pytree_dataclass
class LoopSettings:
    """The loop's settings (:class:`~mpcbuilder.driving.envs.episode.LoopConfig` and the
    scenario's, :class:`~mpcbuilder.driving.envs.highway_config.HighwayConfig`).

    Attributes:
      dt: control period [s] (one traffic frame: simulation = policy frequency).
      perception_range: the adapter's range [m].
      a_range, steer_range: highway-env's action box ``(low, high)`` [m/s^2], [rad].
      n_steps: control steps per episode (static).
      control_steps_per_plan: non-iOCP steps between plans (static).
      offroad_terminal: leaving the road ends the episode (static).
      feedback: the planner reads MPC Builder's feedback (static; the ``"mpcbuilder"``
        method).
    """

    dt: Array
    perception_range: Array
    a_range: Array
    steer_range: Array
    n_steps: int = static(1000)
    control_steps_per_plan: int = static(30)
    offroad_terminal: bool = static(True)
    feedback: bool = static(True)


def loop_settings(config: Any, method: str, control_steps_per_plan: int = 30) -> LoopSettings:
    """The settings of the host loop for a :class:`HighwayConfig` and a method name."""
    if method not in ("mpcbuilder", "direct"):
        raise ValueError(f"the closed loop in JAX runs 'mpcbuilder' or 'direct', got {method!r}")
    if config.discrete or config.simulation_frequency != config.policy_frequency:
        raise ValueError("the closed loop in JAX runs the continuous 20 Hz = 20 Hz scenario")
    f32 = jnp.float32
    return LoopSettings(
        dt=jnp.asarray(config.dt, f32),
        perception_range=jnp.asarray(config.perception_range, f32),
        a_range=jnp.asarray(config.acceleration_range, f32),
        steer_range=jnp.asarray(config.steering_range, f32),
        n_steps=config.n_steps,
        control_steps_per_plan=control_steps_per_plan,
        offroad_terminal=config.offroad_terminal,
        feedback=method == "mpcbuilder",
    )


class Carry(NamedTuple):
    """One episode's state between control steps."""

    scene: Scene
    tasks: BuilderTasks
    solver: Any
    memory: Any
    key: Array  # the planner's
    since_plan: Array  # non-iOCP steps since the last plan (-1: none yet)
    command: Array  # the last decided command
    step: Array
    alive: Array
    crashed: Array
    offroad: Array
    failed: Array  # a non-finite control: the host adapter raises


class SceneRecord(NamedTuple):
    """What the host loop logs of an observation (``_record_scene``)."""

    ego: Array  # (4,)
    lane: Array  # closest lane
    gaps: Array  # (L, 2) front/rear, the metric's membership
    gaps_nearest: Array  # (L, 2), the controller's
    ttc: Array  # own lane
    clearance: Array  # (2,) distance and TTC between bodies, any car


class StepRecord(NamedTuple):
    """One control step as the host loop logs it, plus the decision when one was made."""

    scene: SceneRecord
    u: Array
    task_lane: Array
    command: Array
    status: Array
    alive: Array
    planned: Array
    unsafe: Array
    continues: Array
    relative_to: Array
    idle_in_lane_change: Array
    target_lane: Array
    ignored_gap: Array
    repeat: Array
    gap_draws: Array


def _where(flag: Array, a: Any, b: Any) -> Any:
    return jax.tree.map(lambda x, y: jnp.where(flag, x, y), a, b)


def scene_record(settings: LoopSettings, scene: Scene, road: Road) -> tuple[SceneRecord, Any, Any]:
    """The observation's record (time aside), the observation and its gaps in every lane
    (what the planner reads)."""
    p = observe(scene, road, settings.perception_range)
    gaps = lane_gaps(p, road.width)
    lane = lane_of(p.ego[1], p.lane_centers)
    rec = SceneRecord(
        p.ego,
        lane,
        jnp.stack([gaps.front, gaps.rear], axis=-1),
        nearest_centre_gaps(p),
        gaps.ttc[lane],
        body_clearance(p),
    )
    return rec, p, gaps


def initial_carry(
    settings: LoopSettings,
    planner: GraphPlanner,
    controller: Controller,
    scene: Scene,
    road: Road,
    seed: Array,
) -> Carry:
    """An episode at its start: :meth:`MPCBuilder.reset` and the planner's reset."""
    base = jax.random.key(seed)
    lane = lane_of(scene.y[0], road.lane_y)
    false = jnp.zeros((), bool)
    return Carry(
        scene=scene,
        tasks=initial_tasks(lane),
        solver=initial_solver_state(controller, base),
        memory=planner.initial_memory(road.n_lanes),
        key=jax.random.fold_in(base, 1),
        since_plan=jnp.asarray(-1, jnp.int32),
        command=jnp.asarray(IDLE, jnp.int32),
        step=jnp.zeros((), jnp.int32),
        alive=jnp.ones((), bool),
        crashed=false,
        offroad=false,
        failed=false,
    )


class _Planned(NamedTuple):
    """A step's state between the plan and the solve (one episode)."""

    seen: SceneRecord
    p: Any
    tasks: BuilderTasks
    memory: Any
    key: Array
    command: Array
    since: Array
    plan_now: Array
    decision: dict[str, Array]


def _plan(
    settings: LoopSettings, planner: GraphPlanner, road: Road, c: Carry, idle_continues: bool
) -> _Planned:
    """The observation, and the plan and its request when one is due."""
    seen, p, gaps = scene_record(settings, c.scene, road)
    centres, y = road.lane_y, p.ego[1]
    tasks = c.tasks
    plan_now = c.alive & ((c.since_plan < 0) | (c.since_plan >= settings.control_steps_per_plan))
    key, sub = jax.random.split(c.key)
    fb_valid = tasks.has_feedback & settings.feedback
    command, info, memory = planner.plan(
        planner.params,
        c.memory,
        gaps,
        y,
        centres,
        seen.lane,
        c.step * settings.dt,
        fb_valid,
        tasks.feedback_command,
        tasks.feedback_status,
        sub,
    )
    going_on = continues(tasks, command, y, centres, idle_continues)
    idle_mid = (command == IDLE) & in_progress(tasks, y, centres)
    unsafe = ~going_on & unsafe_at_decision(gaps, lane_offset(command), tasks.task.lane)
    decision = {
        "unsafe": unsafe & plan_now,
        "continues": going_on & plan_now,
        "relative_to": tasks.task.lane,
        "idle_in_lane_change": idle_mid & plan_now,
        "target_lane": info["target_lane"],
        "ignored_gap": info["ignored_gap"] & plan_now,
        "repeat": info["repeat"] & plan_now,
        "gap_draws": jnp.where(plan_now, info["gap_draws"], 0),
    }
    return _Planned(
        seen,
        p,
        _where(plan_now, request(tasks, command, y, centres, idle_continues), tasks),
        _where(plan_now, memory, c.memory),
        key,
        jnp.where(plan_now, command, c.command),
        jnp.where(plan_now, 0, c.since_plan),
        plan_now,
        decision,
    )


def _act(
    settings: LoopSettings,
    controller: Controller,
    road: Road,
    c: Carry,
    pl: _Planned,
    u: Array,
    outcome: Any,
    solver: Any,
) -> tuple[Carry, StepRecord]:
    """The solve's outcome applied to the tasks, one traffic frame, the episode's end."""
    centres = road.lane_y
    tasks, status = advance(
        pl.tasks,
        outcome,
        pl.p.ego[1],
        pl.seen.lane,
        centres,
        use_switcher=controller.use_switcher,
        lesser_evil=controller.lesser_evil,
    )
    finite = jnp.all(jnp.isfinite(u))
    low = jnp.stack([settings.a_range[0], settings.steer_range[0]])
    high = jnp.stack([settings.a_range[1], settings.steer_range[1]])
    scene, _ = frame(c.scene, road, jnp.where(finite, jnp.clip(u, low, high), 0.0), settings.dt)
    since = pl.since + (status != ASSISTED)
    crashed = scene.crashed[0]
    # highway-env's Vehicle.on_road: on its closest lane, margin 0
    lateral = jnp.abs(scene.y[0] - road.lane_y[scene.lane[0]])
    x = scene.x[0]
    offroad = (lateral > road.width / 2) | (x < -LENGTH) | (x >= road.length + LENGTH)
    ended = crashed | (offroad & settings.offroad_terminal) | ~finite
    ended = ended | (c.step + 1 >= settings.n_steps)
    new = Carry(
        scene,
        tasks,
        solver,
        pl.memory,
        pl.key,
        since,
        pl.command,
        c.step + 1,
        c.alive & ~ended,
        c.crashed | crashed,
        c.offroad | offroad,
        c.failed | ~finite,
    )
    record = StepRecord(
        scene=pl.seen,
        u=u,
        task_lane=tasks.task.lane,
        command=pl.command,
        status=status,
        alive=c.alive,
        planned=pl.plan_now,
        **pl.decision,
    )
    return _where(c.alive, new, c._replace(key=pl.key, solver=solver)), record


def episode_step(
    settings: LoopSettings,
    planner: GraphPlanner,
    controller: Controller,
    road: Road,
    c: Carry,
) -> tuple[Carry, StepRecord]:
    """One control step of one episode (see the module docstring); ``vmap`` it for a
    batch, in which each episode computes all three of the switcher's solves."""
    pl = _plan(settings, planner, road, c, controller.idle_continues)
    u, outcome, solver = solve(controller, pl.p, pl.tasks, c.solver)
    return _act(settings, controller, road, c, pl, u, outcome, solver)


def batch_step(
    settings: LoopSettings,
    planner: GraphPlanner,
    controller: Controller,
    road: Road,
    c: Carry,
    chunk: int | None = None,
) -> tuple[Carry, StepRecord]:
    """One control step of a batch of episodes (a leading axis on ``c``), the solves
    scheduled by :func:`~.control.solve_batch` (the iOCP only where it was decided)."""
    plan = functools.partial(_plan, idle_continues=controller.idle_continues)
    pl = jax.vmap(plan, in_axes=(None, None, None, 0))(settings, planner, road, c)
    u, outcome, solver = solve_batch(controller, pl.p, pl.tasks, c.solver, chunk)
    act = jax.vmap(_act, in_axes=(None, None, None, 0, 0, 0, 0, 0))
    return act(settings, controller, road, c, pl, u, outcome, solver)


def run_episodes(
    settings: LoopSettings,
    planner: GraphPlanner,
    controller: Controller,
    road: Road,
    scenes: Scene,
    seeds: Array,
    schedule: str = "gather",
    chunk: int | None = None,
) -> tuple[Carry, StepRecord, SceneRecord]:
    """B episodes to their end, as one program.

    Args:
      settings, planner, controller: the loop (shared by the batch).
      road: the road (shared).
      scenes: B initial scenes (a leading batch axis).
      seeds: ``(B,)`` int episode seeds (MPPI's and the planner's keys).
      schedule: ``"gather"`` (:func:`batch_step`: a ``lax.scan`` over steps of the whole
        batch, the iOCP solved only by the episodes that need it) or ``"select"``
        (:func:`episode_step` under ``vmap``: every episode computes every solve).
      chunk: the gather schedule's iOCP chunk (static; None:
        :func:`~.control.iocp_chunk`).

    Returns:
      ``(final carry, per-step records (B, n_steps, ...), final scene records)``, each
      with a leading B axis.
    """
    init = jax.vmap(initial_carry, in_axes=(None, None, None, 0, None, 0))
    carry = init(settings, planner, controller, scenes, road, seeds)
    if schedule == "gather":

        def body(c: Carry, _):
            return batch_step(settings, planner, controller, road, c, chunk)

        final, records = jax.lax.scan(body, carry, None, length=settings.n_steps)
        records = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), records)  # (B, T, ...)
    elif schedule == "select":

        def one(c: Carry):
            def body(c: Carry, _):
                return episode_step(settings, planner, controller, road, c)

            return jax.lax.scan(body, c, None, length=settings.n_steps)

        final, records = jax.vmap(one)(carry)
    else:
        raise ValueError(f"schedule must be 'gather' or 'select', got {schedule!r}")
    last = jax.vmap(lambda s: scene_record(settings, s, road)[0])(final.scene)
    return final, records, last
