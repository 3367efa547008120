"""The distance between the ego's body and every other car's, on :class:`~.observe.Perceived`
arrays.

The pure-JAX twin of the host's :mod:`mpcbuilder.driving.envs.clearance` (its module
docstring has the definitions: heading-rotated 5 m x 2 m bodies bounded by axis-aligned
boxes, the distance between the boxes, the smallest time-to-collision of a car in the
ego's path), with the ``valid`` mask in place of a varying row count, so that it jits and
vmaps over a batch of scenes. The numbers keep the :class:`~.observe.Perceived`'s dtype.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp

from mpcbuilder.driving.batched.observe import Perceived
from mpcbuilder.driving.scene import VEHICLE_LENGTH, VEHICLE_WIDTH
from mpcbuilder.primitives.vehicles import turned_half_extents

__all__ = ["body_clearance"]

Array = Any


def _half_extents(heading: Array) -> tuple[Array, Array]:
    c, s = jnp.abs(jnp.cos(heading)), jnp.abs(jnp.sin(heading))
    return turned_half_extents(c, s, VEHICLE_LENGTH, VEHICLE_WIDTH)


def body_clearance(p: Perceived) -> Array:
    """``(distance, ttc)``: the smallest clearance to any perceived car [m] and the smallest
    time-to-collision of a car in the ego's path [s] (the host's ``body_clearance``).

    ``inf`` for both without a perceived car.

    Example:
      >>> p = Perceived(ego=jnp.array([0.0, 4.0, 0.0, 25.0]),
      ...               vehicles=jnp.array([[12.0, 4.0, 20.0, 0.0], [3.0, 7.5, 25.0, 0.0],
      ...                                   [1.0, 4.0, 0.0, 0.0]]),
      ...               valid=jnp.array([True, True, False]),  # the third row is not a car
      ...               lane_centers=jnp.array([0.0, 4.0, 8.0]))
      >>> body_clearance(p).tolist()
      [1.5, 1.399999976158142]
    """
    x, y, theta, v = p.ego
    veh = p.vehicles
    ex, ey = _half_extents(theta)
    hx, hy = _half_extents(jnp.arctan2(veh[:, 3], veh[:, 2]))
    dx = jnp.abs(veh[:, 0] - x) - (ex + hx)
    dy = jnp.abs(veh[:, 1] - y) - (ey + hy)
    apart = jnp.hypot(jnp.maximum(dx, 0.0), jnp.maximum(dy, 0.0))
    distance = jnp.where((dx > 0.0) | (dy > 0.0), apart, jnp.maximum(dx, dy))
    v_x = v * jnp.cos(theta)
    closing = jnp.where(veh[:, 0] >= x, v_x - veh[:, 2], veh[:, 2] - v_x)
    safe_closing = jnp.where(closing > 0.0, closing, 1.0)
    ttc = jnp.where(dx <= 0.0, 0.0, jnp.where(closing > 0.0, dx / safe_closing, jnp.inf))
    ttc = jnp.where(p.valid & (dy < 0.0), ttc, jnp.inf)
    distance = jnp.where(p.valid, distance, jnp.inf)
    return jnp.stack([jnp.min(distance, initial=jnp.inf), jnp.min(ttc, initial=jnp.inf)])
