"""What the assigner sees of a traffic scene, as fixed-size arrays: :class:`Perceived`.

The host loop builds an :class:`~mpcbuilder.driving.scene.Observation` from highway-env's
vehicles (:meth:`~mpcbuilder.driving.envs.highway.HighwayAdapter.observe`): the ego's
``(x, y, heading, speed)``, and every other vehicle within ``perception_range`` (Euclidean,
centre to centre, ``<=``; crashed ones included) as ``(x, y, vx, vy)``, nearest first by
``|x - x_ego|`` (a stable sort over ``road.vehicles`` order). :func:`observe` is the same
from a JAX traffic :class:`~mpcbuilder.driving.traffic.Scene` (the ego in slot 0): the
other slots, sorted the same way, with a ``valid`` mask in place of a varying row count
(the perceived vehicles first, in the host's order; the rest after them, masked).

The numbers keep the scene's dtype (float64 under ``jax_enable_x64``), so the assigner's
comparisons are made on the scene's values; the primitives' numbers are cast to float32
when the OCP is built (:mod:`~mpcbuilder.driving.batched.assign`).
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp

from mpcbuilder._pytree import pytree_dataclass
from mpcbuilder.driving.traffic.scene import Road, Scene

__all__ = ["Perceived", "observe"]

Array = Any


@pytree_dataclass
class Perceived:
    """The observation arrays of one scene (batch them with a leading axis).

    Attributes:
      ego: ``(4,)`` ``(x, y, heading, speed)`` of the ego.
      vehicles: ``(M, 4)`` ``(x, y, vx, vy)`` of the other slots, perceived ones first,
        nearest first by ``|x - x_ego|`` (ties in slot order), as
        :attr:`Observation.vehicles <mpcbuilder.driving.scene.Observation.vehicles>` is.
      valid: ``(M,)`` which rows are perceived vehicles (the host's rows).
      lane_centers: ``(L,)`` lane-centre y [m], lane 0 first.
      accelerations: ``(M,)`` each row's acceleration in the last frame [m/s^2], as
        :attr:`Observation.accelerations <mpcbuilder.driving.scene.Observation.accelerations>`;
        None where not measured.
    """

    ego: Array
    vehicles: Array
    valid: Array
    lane_centers: Array
    accelerations: Array | None = None


def observe(scene: Scene, road: Road, perception_range: float | Array = 200.0) -> Perceived:
    """The observation :meth:`HighwayAdapter.observe` builds, from a JAX scene.

    ``(vx, vy) = speed * (cos, sin)(heading + beta)`` with ``beta = arctan(tan(steering) /
    2)`` and the steering each car applied in the last frame, as the adapter computes them;
    the accelerations are those applied in the last frame too.

    Args:
      scene: the traffic scene, the ego in slot 0 (one scene: vmap for a batch).
      road: its road (the lane centres).
      perception_range: the adapter's range [m] (``HighwayConfig.perception_range``, 200).

    Returns:
      The :class:`Perceived` arrays; ``M = scene.n - 1``.

    Example:
      >>> from mpcbuilder.driving.traffic import make_road, make_scene
      >>> s = make_scene([0.0, 30.0, -10.0, 250.0], [4.0, 4.0, 0.0, 8.0], 0.0,
      ...                [25.0, 22.0, 24.0, 20.0], [1, 1, 0, 2])
      >>> p = observe(s, make_road(3))
      >>> p.vehicles[:, 0].tolist(), p.valid.tolist()  # |dx| order, the far car masked
      ([-10.0, 30.0, 250.0], [True, True, False])
    """
    ego = jnp.stack([scene.x[0], scene.y[0], scene.heading[0], scene.speed[0]])
    x, y = scene.x[1:], scene.y[1:]
    course = scene.heading[1:] + jnp.arctan(0.5 * jnp.tan(scene.steering[1:]))
    speed = scene.speed[1:]
    rows = jnp.stack([x, y, speed * jnp.cos(course), speed * jnp.sin(course)], axis=-1)
    dx, dy = x - ego[0], y - ego[1]
    valid = scene.active[1:] & (jnp.hypot(dx, dy) <= perception_range)
    order = jnp.argsort(jnp.where(valid, jnp.abs(dx), jnp.inf), stable=True)
    return Perceived(
        ego=ego,
        vehicles=rows[order],
        valid=valid[order],
        lane_centers=road.lane_y,
        accelerations=scene.acceleration[1:][order],
    )
