"""Lanes: which lane a car is on, and who is ahead of and behind it on a lane.

highway-env's helpers, written for the straight road of :class:`~.scene.Road`:

- ``utils.not_zero`` and ``utils.wrap_to_pi`` (:func:`not_zero`, :func:`wrap_to_pi`);
- ``RoadNetwork.get_closest_lane_index`` (:func:`closest_lane`): the lane minimising
  ``|lateral| + max(s - length, 0) + max(-s, 0) + |wrap(heading - lane heading)|``, the
  first on ties. The heading and longitudinal terms are the same for every lane of a
  straight road, but they are added in highway-env's order, so that the rounding (and a
  near tie) comes out the same;
- ``Road.neighbour_vehicles`` (:func:`neighbours`): over every other vehicle whose centre
  is on the lane with a 1 m margin (``|y - y_lane| <= width / 2 + 1`` and ``-5 <= x <
  length + 5``; a car near a lane line is on both lanes), the front one is the smallest
  ``x >= x_self`` (on a tie the *last* in list order, since highway-env compares with
  ``<=``) and the rear one the largest ``x < x_self`` (on a tie the first). The
  longitudinal coordinate of a straight lane starting at ``x = 0`` is ``x`` itself, exactly.

The search is a masked min/max over an ``(N, N)`` table instead of a loop over the list.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp

from mpcbuilder.driving.traffic.scene import Road, Scene

__all__ = ["VEHICLE_LENGTH", "closest_lane", "neighbours", "not_zero", "wrap_to_pi"]

Array = Any

#: ``AbstractLane.VEHICLE_LENGTH`` [m], the slack at both lane ends.
VEHICLE_LENGTH = 5.0


def not_zero(x: Array, eps: float = 1e-2) -> Array:
    """highway-env's ``utils.not_zero``: ``x`` if ``|x| > eps``, else ``+-eps`` (``+eps`` at 0).

    Example:
      >>> [round(v, 6) for v in not_zero(jnp.array([0.0, -0.001, 3.0])).tolist()]
      [0.01, -0.01, 3.0]
    """
    return jnp.where(jnp.abs(x) > eps, x, jnp.where(x >= 0, eps, -eps))


def wrap_to_pi(x: Array) -> Array:
    """highway-env's ``utils.wrap_to_pi``: ``((x + pi) mod 2 pi) - pi`` (floor modulo)."""
    return jnp.mod(x + jnp.pi, 2 * jnp.pi) - jnp.pi


def closest_lane(road: Road, x: Array, y: Array, heading: Array) -> Array:
    """Index of the closest lane, as ``get_closest_lane_index(position, heading)``.

    Args:
      road: the road.
      x, y, heading: the cars' positions and headings (any shape).

    Returns:
      int32 lane indices of the same shape.
    """
    lat = jnp.abs(y[..., None] - road.lane_y)
    s = x[..., None]
    dist = lat + jnp.maximum(s - road.length, 0) + jnp.maximum(0 - s, 0)
    dist = dist + jnp.abs(wrap_to_pi(heading[..., None] - 0.0))
    return jnp.argmin(dist, axis=-1).astype(jnp.int32)


def on_lane(scene: Scene, road: Road, lane: Array) -> Array:
    """``table[i, j]``: vehicle ``j``'s centre is on lane ``lane[i]`` with a 1 m margin.

    Args:
      scene: the scene.
      road: the road.
      lane: ``(N,)`` a lane per querying vehicle.

    Returns:
      ``(N, N)`` bool, inactive vehicles ``j`` excluded.
    """
    y_lane = road.lane_y[lane]
    lat_ok = jnp.abs(scene.y[None, :] - y_lane[:, None]) <= road.width / 2 + 1
    s_ok = (-VEHICLE_LENGTH <= scene.x) & (scene.x < road.length + VEHICLE_LENGTH)
    return lat_ok & s_ok[None, :] & scene.active[None, :]


def neighbours(scene: Scene, road: Road, lane: Array) -> tuple[Array, Array]:
    """Front and rear vehicle of every vehicle on a given lane (``Road.neighbour_vehicles``).

    Args:
      scene: the scene.
      road: the road.
      lane: ``(N,)`` the lane to search for each vehicle (its own, or a side lane).

    Returns:
      ``(front, rear)``: ``(N,)`` int32 slot indices, -1 where there is none.
    """
    n = scene.n
    idx = jnp.arange(n)
    cand = on_lane(scene, road, lane) & (idx[None, :] != idx[:, None])
    xs, xj = scene.x[:, None], scene.x[None, :]
    ahead = cand & (xs <= xj)
    behind = cand & (xj < xs)
    inf = jnp.asarray(jnp.inf, scene.x.dtype)
    x_front = jnp.min(jnp.where(ahead, xj, inf), axis=1, keepdims=True)
    x_rear = jnp.max(jnp.where(behind, xj, -inf), axis=1, keepdims=True)
    front = jnp.max(jnp.where(ahead & (xj == x_front), idx[None, :], -1), axis=1)
    rear = jnp.min(jnp.where(behind & (xj == x_rear), idx[None, :], n), axis=1)
    rear = jnp.where(rear == n, -1, rear)
    return front.astype(jnp.int32), rear.astype(jnp.int32)
