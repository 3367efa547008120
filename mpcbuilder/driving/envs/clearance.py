"""The distance between the ego's body and every other car's, from an :class:`Observation`.

The near-miss figure of the whole scene, blind to lanes: the own-lane gaps of
:mod:`~mpcbuilder.driving.envs.gaps` miss the car an evasion across a line swerves towards,
and a lane-membership test (a car is in every lane its body overlaps) would count a car
alongside in the next lane as a negative bumper gap the moment the ego's edge touches the
line.

- Each body is a ``VEHICLE_LENGTH x VEHICLE_WIDTH`` rectangle (5 m x 2 m, highway-env's),
  rotated by its heading: the ego's ``theta``, another car's ``atan2(vy, vx)`` (0 when it
  stands still). It is bounded by the axis-aligned box of half-extents
  ``L/2 |cos| + W/2 |sin|`` along x and ``L/2 |sin| + W/2 |cos|`` along y.
- The *clearance* to a car is the distance between the two boxes: the Euclidean distance
  of the per-axis separations where either is positive, else the larger (negative) one,
  a penetration depth. Boxes contain the bodies, so a positive clearance proves there is
  no contact and never overstates the true distance; at zero heading it is exact.
- A car is *in the ego's path* when the boxes overlap laterally. The *time-to-collision*
  to it is its longitudinal separation over the closing speed (the ego's ``v cos(theta)``
  against the car's ``vx``, whichever of the two is behind), 0 once the boxes overlap,
  ``inf`` when opening; the scene's is the smallest over the cars in the path, ahead or
  behind.

:mod:`mpcbuilder.driving.batched.clearance` is the JAX twin, for the in-graph loop: the
same :func:`clearance_arrays` in ``jax.numpy``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from mpcbuilder.driving.scene import VEHICLE_LENGTH, VEHICLE_WIDTH, Observation
from mpcbuilder.primitives.vehicles import turned_half_extents

__all__ = ["Clearance", "body_clearance", "clearance_arrays", "half_extents"]


class Clearance(NamedTuple):
    """The scene's closest approach to the ego's body.

    Attributes:
      distance: the smallest clearance to any car [m] (negative: the boxes overlap;
        ``inf`` with no car in the observation).
      ttc: the smallest time-to-collision of a car in the ego's path [s] (``inf``: none
        closing).
    """

    distance: float
    ttc: float


def half_extents(heading: np.ndarray, xp: Any = np) -> tuple[Any, Any]:
    """Half-extents ``(along x, along y)`` of the axis-aligned box around a car's body
    (``xp``: the array module, NumPy or ``jax.numpy``)."""
    c, s = xp.abs(xp.cos(heading)), xp.abs(xp.sin(heading))
    return turned_half_extents(c, s, VEHICLE_LENGTH, VEHICLE_WIDTH)


def clearance_arrays(ego: Any, vehicles: Any, valid: Any, xp: Any = np) -> Any:
    """``(distance, ttc)`` of :func:`body_clearance` on arrays, in the array module ``xp``
    (NumPy here, ``jax.numpy`` in the in-graph loop's twin, so both compute one formula).

    Args:
      ego: ``(x, y, theta, v)``.
      vehicles: ``(M, 4)`` rows ``(x, y, vx, vy)``.
      valid: ``(M,)`` which rows are cars (masked rows count for nothing).
      xp: the array module.

    Returns:
      A ``(2,)`` array; ``inf`` for both without a valid row.
    """
    x, y, theta, v = ego[0], ego[1], ego[2], ego[3]
    ex, ey = half_extents(theta, xp)
    hx, hy = half_extents(xp.arctan2(vehicles[:, 3], vehicles[:, 2]), xp)
    dx = xp.abs(vehicles[:, 0] - x) - (ex + hx)
    dy = xp.abs(vehicles[:, 1] - y) - (ey + hy)
    apart = xp.hypot(xp.maximum(dx, 0.0), xp.maximum(dy, 0.0))
    distance = xp.where((dx > 0.0) | (dy > 0.0), apart, xp.maximum(dx, dy))
    v_x = v * xp.cos(theta)
    closing = xp.where(vehicles[:, 0] >= x, v_x - vehicles[:, 2], vehicles[:, 2] - v_x)
    safe_closing = xp.where(closing > 0.0, closing, 1.0)  # no division by 0 in either
    ttc = xp.where(dx <= 0.0, 0.0, xp.where(closing > 0.0, dx / safe_closing, xp.inf))
    ttc = xp.where(valid & (dy < 0.0), ttc, xp.inf)
    distance = xp.where(valid, distance, xp.inf)
    return xp.stack([xp.min(distance, initial=xp.inf), xp.min(ttc, initial=xp.inf)])


def body_clearance(observation: Observation) -> Clearance:
    """The clearance between the ego's body and the nearest car's, and the smallest TTC.

    Args:
      observation: the scene (only its perceived cars count).

    Returns:
      The :class:`Clearance` (see the module docstring for the definitions).

    Example:
      >>> obs = Observation(0.0, ego=(0, 4, 0, 25), lane_centers=(0, 4, 8),
      ...                   vehicles=[(12, 4, 20, 0), (3, 7.5, 25, 0)])
      >>> body_clearance(obs)  # 7 m to the leader (TTC 7/5), 1.5 m to the car alongside
      Clearance(distance=1.5, ttc=1.4)
    """
    veh = observation.vehicles
    distance, ttc = clearance_arrays(observation.ego, veh, np.ones(len(veh), bool))
    return Clearance(float(distance), float(ttc))
