"""A traffic scene as fixed-size arrays: :class:`Scene` (the vehicles) and :class:`Road`.

highway-env keeps a Python list of vehicle objects (``road.vehicles``), the ego first, and
each object carries its kinematic state, its controller's targets and its collision
state. The port keeps one array per attribute, one slot per vehicle in the list's order
(slot 0 is the ego, as ``road.vehicles[0]`` is in the project's scenario), so a scene is a
pytree that ``jit`` and ``vmap`` take as it is. Order matters in highway-env (ties in the
neighbour search, the lane-change abort test, the impact of multi-car collisions) and the
slots keep it. A scene with fewer cars than slots leaves the rest ``active = False``: an
inactive slot is nobody's neighbour, collides with nothing and does not move.

The road is highway-env's ``RoadNetwork.straight_road_network``: parallel straight lanes
from ``x = 0`` to ``length``, lane ``l`` centred on ``y = l * width`` with heading 0. Only
what the traffic reads of it is kept (:class:`Road`).

Floats follow JAX's default: float32, float64 when ``jax_enable_x64`` is on.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import numpy as np

from mpcbuilder._pytree import pytree_dataclass

__all__ = ["Road", "Scene", "make_road", "make_scene", "replace", "with_ego_target_speed"]

Array = Any

#: highway-env's ``Vehicle.LENGTH`` and ``Vehicle.WIDTH`` [m].
LENGTH, WIDTH = 5.0, 2.0


def _float(value: Any) -> Array:
    return jnp.asarray(value, dtype=float)  # float64 under x64, float32 otherwise


@pytree_dataclass
class Road:
    """The straight multi-lane road (highway-env's ``straight_road_network``).

    Attributes:
      lane_y: ``(L,)`` lateral position of each lane centre [m], lane 0 first.
      width: lane width [m] (``StraightLane.DEFAULT_WIDTH = 4``).
      length: lane length [m] (10 000).
      speed_limit: the lanes' speed limit [m/s] (30), which clips IDM's target speeds.
    """

    lane_y: Array
    width: Array
    length: Array
    speed_limit: Array

    @property
    def n_lanes(self) -> int:
        """Number of lanes (static: the shape of ``lane_y``)."""
        return self.lane_y.shape[-1]


def make_road(
    lanes: int = 3, width: float = 4.0, length: float = 10000.0, speed_limit: float = 30.0
) -> Road:
    """highway-env's straight road with ``lanes`` lanes.

    Args:
      lanes: number of lanes.
      width: lane width [m].
      length: lane length [m].
      speed_limit: speed limit [m/s].

    Returns:
      The road, in JAX's default float dtype.

    Example:
      >>> make_road(3).lane_y.tolist()
      [0.0, 4.0, 8.0]
    """
    return Road(
        lane_y=_float(np.arange(lanes) * width),
        width=_float(width),
        length=_float(length),
        speed_limit=_float(speed_limit),
    )


@pytree_dataclass
class Scene:
    """Every vehicle of one scene, one slot each, in ``road.vehicles`` order (ego in slot 0).

    Attributes:
      x, y, heading, speed: kinematic state [m, m, rad, m/s].
      length, width: body size [m] (5 x 2).
      lane: index of the closest lane (highway-env's ``lane_index[2]``), int32.
      target_lane: the lateral controller's lane (``target_lane_index[2]``), int32.
      target_speed: IDM's desired speed [m/s]. The project's ego is a plain ``Vehicle``
        without one, which highway-env reads as 0 (see :func:`with_ego_target_speed`).
      delta: IDM's velocity exponent of each NPC (``DELTA``, drawn in [3.5, 4.5]).
      timer: MOBIL's lane-change clock [s].
      crashed: the vehicle has collided (it then brakes with ``a = -v``).
      impact_x, impact_y: displacement from a predicted collision, applied at the next
        frame [m]; ``has_impact`` says whether one is pending (highway-env's ``impact``).
      acceleration, steering: the action applied in the last frame (after highway-env's
        ``clip_actions``) [m/s^2, rad].
      npc: the slot is an ``IDMVehicle`` (acts by IDM and MOBIL, counts in the abort
        test); False for the ego.
      active: the slot holds a vehicle.
    """

    x: Array
    y: Array
    heading: Array
    speed: Array
    length: Array
    width: Array
    lane: Array
    target_lane: Array
    target_speed: Array
    delta: Array
    timer: Array
    crashed: Array
    impact_x: Array
    impact_y: Array
    has_impact: Array
    acceleration: Array
    steering: Array
    npc: Array
    active: Array

    @property
    def n(self) -> int:
        """Number of slots (static)."""
        return self.x.shape[-1]


def make_scene(
    x: Any,
    y: Any,
    heading: Any,
    speed: Any,
    lane: Any,
    target_lane: Any | None = None,
    target_speed: Any | None = None,
    delta: Any = 4.0,
    timer: Any = 0.0,
    npc: Any | None = None,
    crashed: Any = False,
    active: Any = True,
    length: Any = LENGTH,
    width: Any = WIDTH,
    impact: Any | None = None,
    acceleration: Any = 0.0,
    steering: Any = 0.0,
) -> Scene:
    """Build a :class:`Scene` from per-vehicle values (scalars broadcast to every slot).

    Args:
      x, y, heading, speed: ``(N,)`` kinematic state, slot 0 the ego.
      lane: ``(N,)`` current lane index.
      target_lane: ``(N,)`` target lane; None: the current lane.
      target_speed: ``(N,)`` IDM target speed; None: the speed, and 0 for the ego (a plain
        highway-env ``Vehicle``).
      delta: IDM exponent(s).
      timer: MOBIL clock(s) [s].
      npc: ``(N,)`` IDM vehicles; None: every slot but 0.
      crashed, active: flags.
      length, width: body size(s) [m].
      impact: ``(N, 2)`` pending impact displacement, or None for none pending. A NaN row
        means none pending for that vehicle.
      acceleration, steering: last applied action(s).

    Returns:
      The scene in JAX's default float dtype (lanes as int32, flags as bool).

    Example:
      >>> s = make_scene([0.0, 20.0], [4.0, 4.0], 0.0, [25.0, 22.0], [1, 1])
      >>> s.n, s.target_speed.tolist(), s.npc.tolist()
      (2, [0.0, 22.0], [False, True])
    """
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[-1]
    full = lambda v, dtype: np.broadcast_to(np.asarray(v, dtype=dtype), (n,))  # noqa: E731
    if npc is None:
        npc = np.arange(n) > 0
    npc = full(npc, bool)
    if target_speed is None:
        target_speed = np.where(npc, full(speed, np.float64), 0.0)
    lane = full(lane, np.int32)
    target_lane = lane if target_lane is None else full(target_lane, np.int32)
    if impact is None:
        impact = np.full((n, 2), np.nan)
    impact = np.broadcast_to(np.asarray(impact, dtype=np.float64), (n, 2))
    pending = ~np.isnan(impact[:, 0])
    return Scene(
        x=_float(x),
        y=_float(full(y, np.float64)),
        heading=_float(full(heading, np.float64)),
        speed=_float(full(speed, np.float64)),
        length=_float(full(length, np.float64)),
        width=_float(full(width, np.float64)),
        lane=jnp.asarray(lane, dtype=jnp.int32),
        target_lane=jnp.asarray(target_lane, dtype=jnp.int32),
        target_speed=_float(full(target_speed, np.float64)),
        delta=_float(full(delta, np.float64)),
        timer=_float(full(timer, np.float64)),
        crashed=jnp.asarray(full(crashed, bool)),
        impact_x=_float(np.where(pending, impact[:, 0], 0.0)),
        impact_y=_float(np.where(pending, impact[:, 1], 0.0)),
        has_impact=jnp.asarray(pending),
        acceleration=_float(full(acceleration, np.float64)),
        steering=_float(full(steering, np.float64)),
        npc=jnp.asarray(npc),
        active=jnp.asarray(full(active, bool)),
    )


def with_ego_target_speed(scene: Scene, target_speed: Array) -> Scene:
    """Give the ego (slot 0) a target speed, so that NPCs' IDM predicts it as a real car.

    highway-env's IDM reads a follower's ``target_speed`` with ``getattr(v, "target_speed",
    0)``. Under ``ContinuousAction`` the project's ego is a plain ``Vehicle`` without one,
    so IDM predicts ``3 * (1 - (v / 0.01)^DELTA)``, about -1e13 m/s^2, for the ego behind
    any car, and MOBIL's safety test rejects every lane change in front of it: NPCs never
    cut in ahead of the ego (issue #14). With a target speed here (the ego's cruise speed,
    say) they do, as they would in front of a ``ControlledVehicle``. The default scenes
    keep 0, which is highway-env's behaviour exactly.

    Args:
      scene: the scene (batched or not).
      target_speed: the ego's target speed [m/s] (a scalar, or one per batched scene).

    Returns:
      The scene with ``target_speed[..., 0]`` set.
    """
    ts = scene.target_speed
    return replace(scene, target_speed=ts.at[..., 0].set(jnp.asarray(target_speed, ts.dtype)))


def replace(scene: Scene, **fields: Array) -> Scene:
    """A copy of ``scene`` with ``fields`` replaced (the dataclass is frozen).

    Args:
      scene: the scene.
      **fields: new values by field name.

    Returns:
      The new scene.
    """
    values = {k: getattr(scene, k) for k in scene.__dataclass_fields__}
    values.update(fields)
    return Scene(**values)
