"""The low-level controllers of highway-env's ``ControlledVehicle``.

``steering_control(target_lane)`` is a cascade on the target lane's centre line::

    v_lat* = -(1 / 0.6) (y - y_target)                        lateral position -> speed
    psi*   = clip(arcsin(clip(v_lat* / not_zero(v), -1, 1)), -pi/4, pi/4)   -> heading
    r*     = (1 / 0.2) wrap_to_pi(psi* - psi)                 heading -> heading rate
    slip   = arcsin(clip((L / 2) / not_zero(v) * r*, -1, 1))  heading rate -> slip angle
    delta  = clip(arctan(2 tan(slip)), -pi/3, pi/3)           slip -> front-wheel angle

On a straight lane the pursuit look-ahead (``TAU_PURSUIT``) reads a lane heading of 0
everywhere, so it drops out. ``speed_control`` (``KP_A (v* - v)``) is not used by
``IDMVehicle``, whose acceleration is IDM's; it is here for ``ControlledVehicle`` itself.

float32: ``tan(arcsin(+-1))`` is ``tan`` of float32's ``pi/2``, which rounds to the other
side of the pole and changes sign, so a slow lane-changer that saturates the slip steers
the wrong way (off the road). In float32 the port uses ``tan(arcsin(s)) = s / sqrt(1 -
s^2)`` (``+-inf`` at ``s = +-1``, whose ``arctan`` is ``+-pi/2``, clipped to ``+-pi/3`` as
in float64). In float64 it keeps highway-env's expression, bit for bit.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp

from mpcbuilder.driving.traffic.lanes import not_zero, wrap_to_pi
from mpcbuilder.driving.traffic.scene import Road, Scene

__all__ = [
    "KP_A",
    "KP_HEADING",
    "KP_LATERAL",
    "MAX_STEERING_ANGLE",
    "speed_control",
    "steering_control",
]

Array = Any

#: ``ControlledVehicle`` gains (highway-env 1.12).
TAU_ACC, TAU_HEADING, TAU_LATERAL = 0.6, 0.2, 0.6
KP_A = 1 / TAU_ACC
KP_HEADING = 1 / TAU_HEADING
KP_LATERAL = 1 / TAU_LATERAL
MAX_STEERING_ANGLE = jnp.pi / 3


def steering_control(scene: Scene, road: Road, target_lane: Array) -> Array:
    """Front-wheel angle that steers each vehicle to its target lane's centre.

    Args:
      scene: the scene.
      road: the road.
      target_lane: ``(N,)`` lane index to follow.

    Returns:
      ``(N,)`` steering angle [rad] in ``[-pi/3, pi/3]``.
    """
    lateral = scene.y - road.lane_y[target_lane]
    speed = not_zero(scene.speed)
    lateral_speed = -KP_LATERAL * lateral
    heading_cmd = jnp.arcsin(jnp.clip(lateral_speed / speed, -1, 1))
    heading_ref = 0.0 + jnp.clip(heading_cmd, -jnp.pi / 4, jnp.pi / 4)
    rate = KP_HEADING * wrap_to_pi(heading_ref - scene.heading)
    s = jnp.clip(scene.length / 2 / speed * rate, -1, 1)
    if scene.x.dtype == jnp.float64:
        tan_slip = jnp.tan(jnp.arcsin(s))
    else:
        tan_slip = s / jnp.sqrt(1 - s * s)
    steering = jnp.arctan(2 * tan_slip)
    return jnp.clip(steering, -MAX_STEERING_ANGLE, MAX_STEERING_ANGLE)


def speed_control(scene: Scene, target_speed: Array) -> Array:
    """``ControlledVehicle.speed_control``: ``(v* - v) / 0.6`` [m/s^2].

    Args:
      scene: the scene.
      target_speed: desired speeds [m/s].

    Returns:
      The acceleration command of each vehicle.
    """
    return KP_A * (target_speed - scene.speed)
