"""Lane membership, leader and follower on :class:`~.observe.Perceived` arrays.

The same rules as :class:`~mpcbuilder.driving.scene.Observation`'s, without a varying row
count: a vehicle is in the lane whose centre is closest to it (the first on a tie, as
``argmin`` is); the leader of a lane is its nearest vehicle ahead of the ego's centre
(``x > x_ego``), the follower its nearest behind or level (``x <= x_ego``). On equal
``x`` the first row wins, as in ``np.argmin`` over the host's rows: the rows are in the
host's order (:func:`~.observe.observe`), so the tie-break is the host's too.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp

from mpcbuilder.driving.batched.observe import Perceived

__all__ = ["follower", "lane_of", "leader", "leader_index"]

Array = Any


def lane_of(y: Array, lane_centers: Array) -> Array:
    """Index of the closest lane centre of each ``y`` (int32, ``y``'s shape).

    Example:
      >>> lane_of(jnp.array([0.4, 2.0, 7.0]), jnp.array([0.0, 4.0, 8.0])).tolist()
      [0, 0, 2]
    """
    return jnp.argmin(jnp.abs(y[..., None] - lane_centers), axis=-1).astype(jnp.int32)


def _in_lane(p: Perceived, lane: Array) -> Array:
    return p.valid & (lane_of(p.vehicles[:, 1], p.lane_centers) == lane)


def leader(p: Perceived, lane: Array) -> tuple[Array, Array]:
    """The nearest vehicle ahead of the ego in ``lane``: ``((x, y, vx, vy), found)``.

    The row is zeros when none is found.

    Example:
      >>> from mpcbuilder.driving.batched.observe import Perceived
      >>> p = Perceived(ego=jnp.array([0.0, 4.0, 0.0, 25.0]),
      ...               vehicles=jnp.array([[-8.0, 4.0, 24.0, 0.0], [15.0, 4.2, 22.0, 0.0]]),
      ...               valid=jnp.array([True, True]), lane_centers=jnp.array([0.0, 4.0, 8.0]))
      >>> row, found = leader(p, 1)
      >>> row.tolist(), bool(found)
      ([15.0, 4.199999809265137, 22.0, 0.0], True)
    """
    i, found = leader_index(p, lane)
    return jnp.where(found, p.vehicles[i], 0.0), found


def leader_index(p: Perceived, lane: Array) -> tuple[Array, Array]:
    """Row of :func:`leader` in ``p.vehicles``: ``(i, found)`` (``i`` arbitrary if not)."""
    mask = _in_lane(p, lane) & (p.vehicles[:, 0] > p.ego[0])
    return jnp.argmin(jnp.where(mask, p.vehicles[:, 0], jnp.inf)), jnp.any(mask)


def follower(p: Perceived, lane: Array) -> tuple[Array, Array]:
    """The nearest vehicle behind (or level with) the ego in ``lane``: ``(row, found)``."""
    mask = _in_lane(p, lane) & (p.vehicles[:, 0] <= p.ego[0])
    i = jnp.argmax(jnp.where(mask, p.vehicles[:, 0], -jnp.inf))
    found = jnp.any(mask)
    return jnp.where(found, p.vehicles[i], 0.0), found
