"""The Intelligent Driver Model of highway-env's ``IDMVehicle``.

``IDMVehicle.acceleration(ego_vehicle, front_vehicle)`` is a method of the *calling* NPC: it
predicts the acceleration of ``ego_vehicle`` (the caller itself, or another car whose
reaction MOBIL weighs) behind ``front_vehicle`` with the caller's own ``DELTA``::

    a = 3 (1 - (max(v, 0) / |not_zero(clip(v0, 0, speed_limit))|)^DELTA)
        - 3 (d* / not_zero(d))^2                       (only if there is a front car)
    d* = 10 + 1.5 v + v dv / (2 sqrt(15)),  dv = (vel - vel_front) . direction

with ``v0`` the follower's ``target_speed`` (0 for a car without one: the project's plain
``Vehicle`` ego), ``d = x_front - x`` centre to centre (the 5 m length is inside
``DISTANCE_WANTED = 5 + 5``), velocities ``speed * (cos, sin)(heading)`` and ``dv``
projected on the follower's heading. A missing follower accelerates 0. The port takes slot
indices (-1 for "no vehicle") so that every prediction MOBIL makes is one gather and one
vectorised formula, and writes each expression in highway-env's order of operations.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp

from mpcbuilder.driving.traffic.lanes import not_zero
from mpcbuilder.driving.traffic.scene import Road, Scene

__all__ = [
    "ACC_MAX",
    "COMFORT_ACC_MAX",
    "COMFORT_ACC_MIN",
    "DISTANCE_WANTED",
    "TIME_WANTED",
    "acceleration",
    "desired_gap",
]

Array = Any

#: ``IDMVehicle`` constants (highway-env 1.12).
ACC_MAX = 6.0
COMFORT_ACC_MAX = 3.0
COMFORT_ACC_MIN = -5.0
DISTANCE_WANTED = 5.0 + 5.0  # 5 m jam distance + ControlledVehicle.LENGTH
TIME_WANTED = 1.5


def desired_gap(scene: Scene, follower: Array, front: Array) -> Array:
    """IDM's desired gap ``d*`` of ``follower`` behind ``front`` (``desired_gap``, projected).

    Args:
      scene: the scene.
      follower, front: slot indices (any shape, valid slots).

    Returns:
      ``d*`` [m].
    """
    v, h = scene.speed[follower], scene.heading[follower]
    vf, hf = scene.speed[front], scene.heading[front]
    cos, sin = jnp.cos(h), jnp.sin(h)
    dv = (v * cos - vf * jnp.cos(hf)) * cos + (v * sin - vf * jnp.sin(hf)) * sin
    ab = -COMFORT_ACC_MAX * COMFORT_ACC_MIN
    return DISTANCE_WANTED + v * TIME_WANTED + v * dv / (2 * jnp.sqrt(ab))


def acceleration(
    scene: Scene, road: Road, caller_delta: Array, follower: Array, front: Array
) -> Array:
    """IDM acceleration of ``follower`` behind ``front``, as the caller predicts it.

    Args:
      scene: the scene.
      road: the road (its speed limit clips the target speed).
      caller_delta: the calling NPC's ``DELTA`` (broadcast against the indices).
      follower: slot index of the car whose acceleration is predicted, -1 for none (then 0).
      front: slot index of its front car, -1 for none (free road).

    Returns:
      The acceleration [m/s^2], before ``act``'s clip to +-6.

    Example:
      >>> from mpcbuilder.driving.traffic.scene import make_road, make_scene
      >>> s = make_scene([0.0, 30.0], [0.0, 0.0], 0.0, [20.0, 20.0], [0, 0])
      >>> round(float(acceleration(s, make_road(), 4.0, jnp.array(1), jnp.array(-1))), 6)
      0.0
    """
    f = jnp.maximum(follower, 0)
    g = jnp.maximum(front, 0)
    v = scene.speed[f]
    v0 = jnp.clip(scene.target_speed[f], 0, road.speed_limit)
    free = COMFORT_ACC_MAX * (
        1 - jnp.power(jnp.maximum(v, 0) / jnp.abs(not_zero(v0)), caller_delta)
    )
    d = scene.x[g] - scene.x[f]
    gap = COMFORT_ACC_MAX * jnp.power(desired_gap(scene, f, g) / not_zero(d), 2)
    a = jnp.where(front >= 0, free - gap, free)
    return jnp.where(follower >= 0, a, jnp.zeros_like(a))
