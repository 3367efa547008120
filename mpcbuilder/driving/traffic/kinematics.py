"""``Vehicle.step``: highway-env's kinematic bicycle, one forward-Euler step per frame.

In order, for every vehicle (the ego included; it is a plain ``Vehicle``):

1. ``clip_actions``: a crashed car steers 0 and brakes with ``a = -v`` (so it slows by 5 %
   per 20 Hz frame); above ``MAX_SPEED = 40`` the acceleration is capped at ``40 - v``
   (below -40, floored at ``-40 - v``);
2. ``beta = arctan(tan(delta) / 2)``; ``x += v cos(psi + beta) dt``, ``y += v sin(psi +
   beta) dt`` (the old heading and speed on the right);
3. a pending impact (from the last frame's collision test) is added to the position and
   the car is marked crashed;
4. ``psi += v sin(beta) / (L / 2) dt``; ``v += a dt``;
5. the lane index becomes the closest lane (``on_state_update``).

``IDMVehicle.step`` adds ``dt`` to the lane-change timer first. The project's
:class:`~mpcbuilder.primitives.KinematicBicycle` is the same model.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp

from mpcbuilder.driving.traffic.lanes import closest_lane
from mpcbuilder.driving.traffic.scene import Road, Scene, replace

__all__ = ["MAX_SPEED", "MIN_SPEED", "clip_actions", "integrate"]

Array = Any

#: ``Vehicle.MAX_SPEED`` and ``MIN_SPEED`` [m/s].
MAX_SPEED, MIN_SPEED = 40.0, -40.0


def clip_actions(scene: Scene, acceleration: Array, steering: Array) -> tuple[Array, Array]:
    """``Vehicle.clip_actions``: the action each vehicle actually applies.

    Args:
      scene: the scene (its speeds and crash flags).
      acceleration, steering: ``(N,)`` commanded action [m/s^2, rad].

    Returns:
      The applied ``(acceleration, steering)``.
    """
    steering = jnp.where(scene.crashed, jnp.zeros_like(steering), steering)
    acceleration = jnp.where(scene.crashed, -1.0 * scene.speed, acceleration)
    v = scene.speed
    over = jnp.minimum(acceleration, 1.0 * (MAX_SPEED - v))
    under = jnp.maximum(acceleration, 1.0 * (MIN_SPEED - v))
    acceleration = jnp.where(v > MAX_SPEED, over, jnp.where(v < MIN_SPEED, under, acceleration))
    return acceleration, steering


def integrate(scene: Scene, road: Road, acceleration: Array, steering: Array, dt: Array) -> Scene:
    """One ``IDMVehicle.step`` / ``Vehicle.step`` of every active vehicle.

    Args:
      scene: the scene.
      road: the road.
      acceleration, steering: ``(N,)`` commanded action [m/s^2, rad].
      dt: time step [s].

    Returns:
      The scene after the step: state, applied action, lanes, timers, pending impacts
      consumed.
    """
    a, delta = clip_actions(scene, acceleration, steering)
    beta = jnp.arctan(1 / 2 * jnp.tan(delta))
    course = scene.heading + beta
    x = scene.x + scene.speed * jnp.cos(course) * dt
    y = scene.y + scene.speed * jnp.sin(course) * dt
    x = jnp.where(scene.has_impact, x + scene.impact_x, x)
    y = jnp.where(scene.has_impact, y + scene.impact_y, y)
    heading = scene.heading + scene.speed * jnp.sin(beta) / (scene.length / 2) * dt
    speed = scene.speed + a * dt
    on = scene.active
    x, y = jnp.where(on, x, scene.x), jnp.where(on, y, scene.y)
    heading, speed = jnp.where(on, heading, scene.heading), jnp.where(on, speed, scene.speed)
    timer = jnp.where(on & scene.npc, scene.timer + dt, scene.timer)
    lane = jnp.where(on, closest_lane(road, x, y, heading), scene.lane)
    return replace(
        scene,
        x=x,
        y=y,
        heading=heading,
        speed=speed,
        lane=lane,
        timer=timer,
        crashed=scene.crashed | (scene.has_impact & on),
        has_impact=jnp.zeros_like(scene.has_impact),
        impact_x=jnp.zeros_like(scene.impact_x),
        impact_y=jnp.zeros_like(scene.impact_y),
        acceleration=jnp.where(on, a, scene.acceleration),
        steering=jnp.where(on, delta, scene.steering),
    )
