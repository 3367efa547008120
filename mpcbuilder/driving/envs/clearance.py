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

:mod:`mpcbuilder.driving.batched.clearance` is the JAX twin, for the in-graph loop.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from mpcbuilder.driving.scene import VEHICLE_LENGTH, VEHICLE_WIDTH, Observation
from mpcbuilder.primitives.vehicles import turned_half_extents

__all__ = ["Clearance", "body_clearance", "half_extents"]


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


def half_extents(heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half-extents ``(along x, along y)`` of the axis-aligned box around a car's body."""
    c, s = np.abs(np.cos(heading)), np.abs(np.sin(heading))
    return turned_half_extents(c, s, VEHICLE_LENGTH, VEHICLE_WIDTH)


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
    if not len(veh):
        return Clearance(math.inf, math.inf)
    x, y, theta, v = (float(e) for e in observation.ego)
    ex, ey = half_extents(np.array(theta))
    hx, hy = half_extents(np.arctan2(veh[:, 3], veh[:, 2]))
    dx = np.abs(veh[:, 0] - x) - (ex + hx)
    dy = np.abs(veh[:, 1] - y) - (ey + hy)
    apart = np.hypot(np.maximum(dx, 0.0), np.maximum(dy, 0.0))
    distance = np.where((dx > 0.0) | (dy > 0.0), apart, np.maximum(dx, dy))
    v_x = v * math.cos(theta)
    closing = np.where(veh[:, 0] >= x, v_x - veh[:, 2], veh[:, 2] - v_x)
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(dx <= 0.0, 0.0, np.where(closing > 0.0, dx / closing, np.inf))
    ttc = np.where(dy < 0.0, ttc, np.inf)
    return Clearance(float(distance.min()), float(ttc.min()))
