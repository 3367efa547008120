"""Where scenes come from: a real highway-env environment, or ``jax.random``.

The spawn is the traffic's only randomness (``road.np_random``). highway-env's
``Vehicle.create_random`` puts each new car in a uniformly drawn lane, at a speed drawn in
``U(0.7, 0.8) * speed_limit`` (the ego: given), ``offset * U(0.9, 1.1)`` ahead of the
front-most car so far (the first car: ``3 offset`` plus that), with ``offset = spacing (12
+ speed) exp(-5/40 * lanes)``; ``randomize_behavior`` then draws the NPC's IDM exponent in
``U(3.5, 4.5)``, and ``IDMVehicle.__init__`` sets its lane-change timer to ``(x + y) pi mod
1``. The project's scenario (``TrafficAroundEgoEnv``) spawns ``n_behind`` NPCs, then the
ego (``ego_spacing``, 25 m/s), then the rest, and puts the ego first in the list.

- :func:`scene_from_env` reads a reset (or running) environment, so the project's seeds
  give the very scenes its highway-env loop drives (highway-env is imported only here).
- :func:`random_scene` draws the same distributions with ``jax.random`` (own seeds: the
  scenes are not numpy's), jit- and vmap-able over keys.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpcbuilder.driving.traffic.scene import LENGTH, WIDTH, Road, Scene, make_road, make_scene

__all__ = ["STATE_FIELDS", "SpawnConfig", "env_states", "random_scene", "scene_from_env"]

Array = Any


#: The fields :func:`env_states` reads, in its column order (the :class:`Scene` names).
STATE_FIELDS = ("x", "y", "heading", "speed", "lane", "target_lane", "crashed")


def env_states(vehicles: Any) -> np.ndarray:
    """highway-env vehicles' :data:`STATE_FIELDS` as an ``(N, 7)`` float64 array, to compare
    with a rollout of the port (the ego, which has no target lane, reports its lane)."""
    return np.array(
        [
            [
                v.position[0],
                v.position[1],
                v.heading,
                v.speed,
                v.lane_index[2],
                getattr(v, "target_lane_index", v.lane_index)[2],
                v.crashed,
            ]
            for v in vehicles
        ],
        dtype=np.float64,
    )


def scene_from_env(env: Any, slots: int | None = None) -> tuple[Scene, Road]:
    """The scene and road of a highway-env environment, as they are now.

    Args:
      env: a highway-env environment on a straight road (``highway-v0`` or the project's
        ``TrafficAroundEgoEnv``; wrappers are unwrapped) after ``reset``.
      slots: pad the scene to this many slots with inactive vehicles (None: one slot per
        vehicle), so that scenes of different sizes share a shape.

    Returns:
      ``(scene, road)``; slot ``i`` is ``env.road.vehicles[i]`` (the ego first).

    Raises:
      ValueError: the road is not one straight road, it holds static objects, or a vehicle
        is of a class the port does not model (NPCs must be ``IDMVehicle``; others must be
        plain ``Vehicle``).
    """
    from highway_env.road.lane import StraightLane
    from highway_env.vehicle.behavior import IDMVehicle
    from highway_env.vehicle.kinematics import Vehicle

    env = getattr(env, "unwrapped", env)
    road = env.road
    graph = road.network.graph
    if len(graph) != 1 or any(len(to) != 1 for to in graph.values()):
        raise ValueError("the port models one straight road (one network edge)")
    lanes = next(iter(next(iter(graph.values())).values()))
    if not all(type(lane) is StraightLane for lane in lanes):
        raise ValueError("every lane must be a StraightLane")
    if road.objects:
        raise ValueError("static road objects are not modelled")
    if any(not np.allclose(lane.direction, [1.0, 0.0]) or lane.start[0] != 0 for lane in lanes):
        raise ValueError("lanes must start at x = 0 with heading 0")
    out = make_road(
        lanes=len(lanes),
        width=float(lanes[0].width),
        length=float(lanes[0].length),
        speed_limit=float(lanes[0].speed_limit),
    )
    out = dataclasses.replace(out, lane_y=jnp.asarray([lane.start[1] for lane in lanes], float))
    rows = []
    for v in road.vehicles:
        npc = type(v) is IDMVehicle
        if not npc and type(v) is not Vehicle:
            raise ValueError(f"{type(v).__name__} is not modelled (IDMVehicle or Vehicle)")
        if npc and (not v.enable_lane_change or v.route):
            raise ValueError("NPCs must change lanes freely and have no route")
        impact = (np.nan, np.nan) if v.impact is None else tuple(v.impact)
        rows.append(
            (
                *v.position,
                v.heading,
                v.speed,
                v.lane_index[2],
                v.target_lane_index[2] if npc else v.lane_index[2],
                v.target_speed if npc else getattr(v, "target_speed", 0.0),
                v.DELTA if npc else 4.0,
                v.timer if npc else 0.0,
                npc,
                v.crashed,
                v.LENGTH,
                v.WIDTH,
                *impact,
                float(v.action.get("acceleration", 0.0)),
                float(v.action.get("steering", 0.0)),
                True,
            )
        )
    n = len(rows) if slots is None else slots
    if n < len(rows):
        raise ValueError(f"{len(rows)} vehicles do not fit in {slots} slots")
    pad = (-1000.0, 0.0, 0.0, 0.0, 0, 0, 0.0, 4.0, 0.0, False, False, LENGTH, WIDTH)
    rows += [(*pad, np.nan, np.nan, 0.0, 0.0, False)] * (n - len(rows))
    c = list(zip(*rows, strict=True))
    scene = make_scene(
        x=c[0],
        y=c[1],
        heading=c[2],
        speed=c[3],
        lane=c[4],
        target_lane=c[5],
        target_speed=c[6],
        delta=c[7],
        timer=c[8],
        npc=c[9],
        crashed=c[10],
        length=c[11],
        width=c[12],
        impact=np.stack([c[13], c[14]], axis=-1),
        acceleration=c[15],
        steering=c[16],
        active=c[17],
    )
    return scene, out


@dataclasses.dataclass(frozen=True)
class SpawnConfig:
    """The spawn of the project's scenario (``HighwayConfig``'s defaults).

    Hashable: pass it as a static argument to ``jax.jit``.

    Attributes:
      lanes: number of lanes.
      vehicles_count: NPCs (those behind the ego included).
      n_behind: NPCs spawned before the ego, hence behind it.
      density: ``vehicles_density``; the NPCs' spacing is ``1 / density``.
      ego_speed: the ego's initial speed [m/s].
      ego_spacing: the ego's spacing factor; None: ``1 / density``.
      initial_lane: the ego's lane; None: drawn.
      speed_limit, width, length: the road's.
    """

    lanes: int = 3
    vehicles_count: int = 40
    n_behind: int = 10
    density: float = 2.0
    ego_speed: float = 25.0
    ego_spacing: float | None = None
    initial_lane: int | None = None
    speed_limit: float = 30.0
    width: float = 4.0
    length: float = 10000.0

    def road(self) -> Road:
        """The road these scenes are on."""
        return make_road(self.lanes, self.width, self.length, self.speed_limit)


def random_scene(key: Array, config: SpawnConfig = SpawnConfig()) -> Scene:
    """A scene drawn with ``jax.random`` from highway-env's spawn distributions.

    Args:
      key: a PRNG key (``jax.vmap`` over keys for a batch).
      config: the scenario (static under ``jax.jit``).

    Returns:
      The scene, ``vehicles_count + 1`` slots, the ego in slot 0.

    Example:
      >>> s = random_scene(jax.random.key(0))
      >>> s.n, bool(s.x[0] > s.x[1:11].max()), bool(s.x[0] < s.x[11:].min())
      (41, True, True)
    """
    n = config.vehicles_count + 1
    nb = config.n_behind
    order = np.concatenate([np.arange(1, nb + 1), [0], np.arange(nb + 1, n)])
    factor = np.exp(-5 / 40 * config.lanes)
    ego_spacing = 1 / config.density if config.ego_spacing is None else config.ego_spacing
    dtype = jnp.asarray(0.0, float).dtype

    def draw(carry: tuple[Array, Array], item: tuple[Array, Array]):
        front, exists = carry
        k, slot = item
        k_lane, k_speed, k_x, k_delta = jax.random.split(k, 4)
        ego = slot == 0
        lane = jax.random.randint(k_lane, (), 0, config.lanes)
        if config.initial_lane is not None:
            lane = jnp.where(ego, config.initial_lane, lane)
        lo, hi = 0.7 * config.speed_limit, 0.8 * config.speed_limit
        speed = jax.random.uniform(k_speed, (), dtype, lo, hi)
        speed = jnp.where(ego, jnp.asarray(config.ego_speed, dtype), speed)
        spacing = jnp.where(ego, ego_spacing, 1 / config.density)
        offset = spacing * (12 + 1.0 * speed) * factor
        x = jnp.where(exists, front, 3 * offset)
        x = x + offset * jax.random.uniform(k_x, (), dtype, 0.9, 1.1)
        y = lane * jnp.asarray(config.width, dtype)
        delta = jax.random.uniform(k_delta, (), dtype, 3.5, 4.5)
        timer = jnp.mod((x + y) * jnp.pi, 1.0)
        row = (x, y, speed, lane.astype(jnp.int32), delta, timer)
        return (jnp.maximum(front, x), jnp.asarray(True)), row

    keys = jax.random.split(key, n)
    init = (jnp.asarray(-jnp.inf, dtype), jnp.asarray(False))
    _, (x, y, speed, lane, delta, timer) = jax.lax.scan(draw, init, (keys, jnp.asarray(order)))
    inv = np.argsort(order)  # draw index of each slot
    x, y, speed, lane, delta, timer = (a[inv] for a in (x, y, speed, lane, delta, timer))
    npc = jnp.arange(n) > 0
    zeros = jnp.zeros(n, dtype)
    return Scene(
        x=x,
        y=y,
        heading=zeros,
        speed=speed,
        length=jnp.full(n, LENGTH, dtype),
        width=jnp.full(n, WIDTH, dtype),
        lane=lane,
        target_lane=lane,
        target_speed=jnp.where(npc, speed, 0.0),
        delta=jnp.where(npc, delta, 4.0),
        timer=jnp.where(npc, timer, 0.0),
        crashed=jnp.zeros(n, bool),
        impact_x=zeros,
        impact_y=zeros,
        has_impact=jnp.zeros(n, bool),
        acceleration=zeros,
        steering=zeros,
        npc=npc,
        active=jnp.ones(n, bool),
    )
