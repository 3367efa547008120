"""One simulation frame of highway-env's traffic: ``road.act()`` then ``road.step(dt)``.

highway-env's ``AbstractEnv._simulate`` runs, per frame: the ego's action is set (the
project's ``ContinuousAction``: ``ego.act({"acceleration", "steering"})``), ``road.act()``
lets every vehicle choose its action from the *current* states (the ego keeps the one it
was given; an ``IDMVehicle`` that has crashed does nothing), ``road.step(dt)`` integrates
every vehicle and then tests collisions. There is no randomness after the spawn.

:func:`act` is ``IDMVehicle.act`` for every NPC at once: MOBIL and the abort test
(:mod:`~.mobil`), the steering controller on the (new) target lane (:mod:`~.lateral`),
IDM behind the front car of the current lane and, during a lane change, the smaller of
that and IDM behind the front car of the target lane, clipped to +-6 m/s^2
(:mod:`~.idm`). :func:`frame` adds the ego's action, :mod:`~.kinematics` and
:mod:`~.collisions`; :func:`rollout` scans frames. The ego (slot 0) is driven from
outside: its ``(a, delta)`` is an input, integrated with highway-env's kinematics (which
is what the project's ``KinematicBicycle`` is), or its state may be given outright
(``ego_state``) for an ego integrated elsewhere.

All functions are pure and take fixed shapes, so ``jax.jit`` (``partners`` static) and
``jax.vmap`` over scenes apply directly:

    >>> from mpcbuilder.driving.traffic.scene import make_road, make_scene
    >>> s = make_scene([0.0, 30.0], [4.0, 4.0], 0.0, [25.0, 22.0], [1, 1], timer=0.5)
    >>> s, info = jax.jit(frame)(s, make_road(), jnp.array([0.0, 0.0]))  # one compilation
    >>> round(float(s.x[0]), 6), bool(info.crash.any())
    (1.25, False)
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from mpcbuilder.driving.traffic.collisions import DEFAULT_PARTNERS, collide
from mpcbuilder.driving.traffic.idm import ACC_MAX, acceleration
from mpcbuilder.driving.traffic.kinematics import integrate
from mpcbuilder.driving.traffic.lanes import closest_lane, neighbours
from mpcbuilder.driving.traffic.lateral import MAX_STEERING_ANGLE, steering_control
from mpcbuilder.driving.traffic.mobil import LaneDecision, lane_change_policy
from mpcbuilder.driving.traffic.scene import Road, Scene, replace

__all__ = ["DT", "FrameInfo", "act", "frame", "rollout", "with_ego_state"]

Array = Any

#: The project's frame: simulation 20 Hz [s].
DT = 1 / 20


class FrameInfo(NamedTuple):
    """Events of one frame, per slot (``missed`` per scene).

    Attributes:
      lane_change: MOBIL started a lane change (the target lane moved off the lane).
      abort: a lane change was aborted (the target lane set back to the current lane).
      crash: the vehicle became crashed in this frame (an intersection found now, or a
        pending impact applied).
      missed: collision pairs that passed the pre-check but were not tested (0: exact).
    """

    lane_change: Array
    abort: Array
    crash: Array
    missed: Array


def act(scene: Scene, road: Road) -> tuple[Array, Array, LaneDecision]:
    """``IDMVehicle.act`` of every NPC from the frame's current states.

    Args:
      scene: the scene.
      road: the road.

    Returns:
      ``(acceleration, steering, decision)``: the NPCs' commanded action ``(N,)`` (values
      in non-NPC or crashed slots are meaningless) and the lane decision.
    """
    decision = lane_change_policy(scene, road)
    target = decision.target_lane
    steering = steering_control(scene, road, target)
    steering = jnp.clip(steering, -MAX_STEERING_ANGLE, MAX_STEERING_ANGLE)
    me = jnp.arange(scene.n)
    front, _ = neighbours(scene, road, scene.lane)
    a = acceleration(scene, road, scene.delta, me, front)
    target_front, _ = neighbours(scene, road, target)
    a_target = acceleration(scene, road, scene.delta, me, target_front)
    a = jnp.where(scene.lane != target, jnp.minimum(a, a_target), a)
    return jnp.clip(a, -ACC_MAX, ACC_MAX), steering, decision


def with_ego_state(scene: Scene, road: Road, state: Array) -> Scene:
    """Overwrite the ego's (slot 0) ``(x, y, heading, speed)``; the lane follows.

    Args:
      scene: the scene (one, not batched; vmap for a batch).
      road: the road.
      state: ``(4,)`` the ego's state [m, m, rad, m/s].

    Returns:
      The scene with slot 0 replaced and its lane index recomputed.
    """
    state = jnp.asarray(state, scene.x.dtype)
    x, y = scene.x.at[0].set(state[0]), scene.y.at[0].set(state[1])
    heading, speed = scene.heading.at[0].set(state[2]), scene.speed.at[0].set(state[3])
    lane = scene.lane.at[0].set(closest_lane(road, state[0], state[1], state[2]))
    return replace(scene, x=x, y=y, heading=heading, speed=speed, lane=lane)


def frame(
    scene: Scene,
    road: Road,
    ego_action: Array,
    dt: Array = DT,
    *,
    partners: int | None = DEFAULT_PARTNERS,
    ego_state: Array | None = None,
) -> tuple[Scene, FrameInfo]:
    """One highway-env frame: the ego's action, ``road.act()``, ``road.step(dt)``.

    Args:
      scene: the scene (one; ``jax.vmap`` for a batch).
      road: the road.
      ego_action: ``(2,)`` the ego's ``(acceleration, steering)`` in SI units (what
        ``ContinuousAction`` hands the ego after its ``lmap``) [m/s^2, rad].
      dt: frame length [s] (``1 / simulation_frequency``).
      partners: collision partners per car given the full test (static; None for all).
      ego_state: optional ``(4,)`` ego state after the frame, replacing the integrated one
        (before the collision test), for an ego simulated elsewhere.

    Returns:
      ``(scene, info)`` after the frame.
    """
    dt = jnp.asarray(dt, scene.x.dtype)
    a, steering, decision = act(scene, road)
    acting = scene.npc & scene.active & ~scene.crashed
    ego_action = jnp.asarray(ego_action, scene.x.dtype)
    a = jnp.where(acting, a, scene.acceleration).at[0].set(ego_action[0])
    steering = jnp.where(acting, steering, scene.steering).at[0].set(ego_action[1])
    decided = replace(
        scene,
        target_lane=jnp.where(acting, decision.target_lane, scene.target_lane),
        timer=jnp.where(acting, decision.timer, scene.timer),
    )
    moved = integrate(decided, road, a, steering, dt)
    if ego_state is not None:
        moved = with_ego_state(moved, road, ego_state)
    after, missed = collide(moved, dt, partners)
    info = FrameInfo(
        lane_change=decision.lane_change & acting,
        abort=decision.abort & acting,
        crash=after.crashed & ~scene.crashed,
        missed=missed,
    )
    return after, info


def rollout(
    scene: Scene,
    road: Road,
    ego_actions: Array,
    dt: Array = DT,
    *,
    partners: int | None = DEFAULT_PARTNERS,
) -> tuple[Scene, tuple[Scene, FrameInfo]]:
    """``T`` frames by ``lax.scan``, the ego driven by a sequence of actions.

    Args:
      scene: the initial scene.
      road: the road.
      ego_actions: ``(T, 2)`` the ego's ``(acceleration, steering)`` per frame.
      dt: frame length [s].
      partners: see :func:`frame` (static).

    Returns:
      ``(final, (scenes, infos))``: the last scene, and every frame's scene and events
      stacked along a leading ``T`` axis.
    """

    def body(s: Scene, u: Array) -> tuple[Scene, tuple[Scene, FrameInfo]]:
        s, info = frame(s, road, u, dt, partners=partners)
        return s, (s, info)

    return jax.lax.scan(body, scene, ego_actions)
