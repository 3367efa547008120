"""Bumper gaps and time-to-collision in every lane, on :class:`~.observe.Perceived` arrays.

The pure-JAX twin of the host's :mod:`mpcbuilder.driving.envs.gaps` (the experiment's "safe
lane change" metric): the same definitions, for all ``L`` lanes at once and with a
``valid`` mask in place of a varying row count, so that it jits and vmaps over a batch of
scenes. :func:`lane_gaps` and :func:`unsafe_at_decision` use the host's *body-overlap*
definition (a vehicle is in every lane its body overlaps, ``|y - y_L| <= lane_width / 2 +
VEHICLE_WIDTH / 2``; the leader is the member with the smallest ``x >= x_ego``, the
follower the one with the largest ``x < x_ego``; first row on equal ``x``, as ``np.argmin``
/ ``np.argmax`` over the host's rows). :func:`nearest_centre_gaps` gives the gaps by the
controller's *nearest-centre* definition instead (:mod:`~.neighbours`: one lane per
vehicle, the leader strictly ahead, the follower level or behind), as the host's function
of that name does. The numbers keep the :class:`~.observe.Perceived`'s dtype (float64 under
``jax_enable_x64``, where they equal the host's).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from mpcbuilder.driving.batched.neighbours import follower, leader
from mpcbuilder.driving.batched.observe import Perceived
from mpcbuilder.driving.envs.gaps import SAFE_LANE_CHANGE_GAP
from mpcbuilder.driving.scene import VEHICLE_LENGTH, VEHICLE_WIDTH

__all__ = ["LaneGapArrays", "lane_gaps", "nearest_centre_gaps", "unsafe_at_decision"]

Array = Any


class LaneGapArrays(NamedTuple):
    """The ego's gaps in every lane by the metric's definition (body overlap).

    Attributes (``L`` lanes):
      front: ``(L,)`` bumper gap to the leader [m], ``inf`` without one.
      rear: ``(L,)`` bumper gap to the follower [m], ``inf`` without one.
      ttc: ``(L,)`` time-to-collision to the leader [s] (``inf`` when not closing or no
        leader, 0 once the gap is negative).
      leader, follower: ``(L, 4)`` their ``(x, y, vx, vy)``, zeros where there is none.
      has_leader, has_follower: ``(L,)`` bool.
    """

    front: Array
    rear: Array
    ttc: Array
    leader: Array
    follower: Array
    has_leader: Array
    has_follower: Array


def lane_gaps(p: Perceived, lane_width: float | Array = 4.0) -> LaneGapArrays:
    """Bumper gaps, TTC, leader and follower of the ego in every lane (body overlap).

    Lane ``l`` of the result is the host's ``lane_gaps(obs, l)``
    (:func:`mpcbuilder.driving.envs.gaps.lane_gaps`) on the same observation.

    Args:
      p: the observation arrays of one scene (vmap for a batch).
      lane_width: the lane width [m] (``Observation.lane_width``).

    Returns:
      The :class:`LaneGapArrays`, ``inf`` gaps where there is no such vehicle.

    Example:
      >>> p = Perceived(ego=jnp.array([0.0, 4.0, 0.0, 25.0]),
      ...               vehicles=jnp.array([[20.0, 4.0, 20.0, 0.0], [-8.0, 5.5, 25.0, 0.0],
      ...                                   [9.0, 4.0, 0.0, 0.0]]),
      ...               valid=jnp.array([True, True, False]),  # the third row is not a car
      ...               lane_centers=jnp.array([0.0, 4.0, 8.0]))
      >>> g = lane_gaps(p)
      >>> g.front.tolist(), g.rear.tolist(), g.ttc.tolist()  # the car at y = 5.5 is in 1 and 2
      ([inf, 15.0, inf], [inf, 3.0, 3.0], [inf, 3.0, inf])
    """
    x, y = p.vehicles[:, 0], p.vehicles[:, 1]
    x_ego = p.ego[0]
    reach = lane_width / 2 + VEHICLE_WIDTH / 2
    member = p.valid & (jnp.abs(y - p.lane_centers[:, None]) <= reach)  # (L, M)
    ahead = member & (x >= x_ego)
    behind = member & (x < x_ego)
    has_leader, has_follower = jnp.any(ahead, axis=-1), jnp.any(behind, axis=-1)
    lead = p.vehicles[jnp.argmin(jnp.where(ahead, x, jnp.inf), axis=-1)]  # first on a tie
    follow = p.vehicles[jnp.argmax(jnp.where(behind, x, -jnp.inf), axis=-1)]
    lead = jnp.where(has_leader[:, None], lead, 0.0)
    follow = jnp.where(has_follower[:, None], follow, 0.0)
    front = jnp.where(has_leader, lead[:, 0] - x_ego - VEHICLE_LENGTH, jnp.inf)
    rear = jnp.where(has_follower, x_ego - follow[:, 0] - VEHICLE_LENGTH, jnp.inf)
    closing = p.ego[3] * jnp.cos(p.ego[2]) - lead[:, 2]
    ttc = jnp.where(closing > 0.0, front / jnp.where(closing > 0.0, closing, 1.0), jnp.inf)
    ttc = jnp.where(has_leader, jnp.where(front <= 0.0, 0.0, ttc), jnp.inf)
    return LaneGapArrays(front, rear, ttc, lead, follow, has_leader, has_follower)


def nearest_centre_gaps(p: Perceived) -> Array:
    """Bumper gaps ``(front, rear)`` in every lane as the controller's assigner sees them.

    Nearest-centre membership, the leader strictly ahead (``x > x_ego``), the follower level
    or behind (:func:`~.neighbours.leader`, :func:`~.neighbours.follower`); row ``l`` is the
    host's ``nearest_centre_gaps(obs, l)``. Not the metric's definition (:func:`lane_gaps`).

    Args:
      p: the observation arrays of one scene (vmap for a batch).

    Returns:
      ``(L, 2)``: ``(front, rear)`` per lane [m], ``inf`` where there is no such vehicle.

    Example:
      >>> p = Perceived(ego=jnp.array([0.0, 4.0, 0.0, 25.0]),
      ...               vehicles=jnp.array([[20.0, 6.1, 20.0, 0.0], [-8.0, 5.5, 25.0, 0.0]]),
      ...               valid=jnp.array([True, True]), lane_centers=jnp.array([0.0, 4.0, 8.0]))
      >>> nearest_centre_gaps(p).tolist()  # the car 2.1 m off lane 1's centre is lane 2's
      [[inf, inf], [inf, 3.0], [15.0, inf]]
      >>> g = lane_gaps(p)  # the body-overlap metric counts it in lanes 1 and 2
      >>> g.front.tolist(), g.rear.tolist()
      ([inf, 15.0, 15.0], [inf, 3.0, 3.0])
    """
    lanes = jnp.arange(p.lane_centers.shape[-1])
    lead, has_leader = jax.vmap(lambda lane: leader(p, lane))(lanes)
    follow, has_follower = jax.vmap(lambda lane: follower(p, lane))(lanes)
    x_ego = p.ego[0]
    front = jnp.where(has_leader, lead[:, 0] - x_ego - VEHICLE_LENGTH, jnp.inf)
    rear = jnp.where(has_follower, x_ego - follow[:, 0] - VEHICLE_LENGTH, jnp.inf)
    return jnp.stack([front, rear], axis=-1)


def unsafe_at_decision(
    gaps: LaneGapArrays,
    offset: int | Array,
    relative_to: int | Array,
    min_gap: float | Array = SAFE_LANE_CHANGE_GAP,
) -> Array:
    """Whether a command is an unsafe lane change at the moment it is decided.

    The host's :func:`~mpcbuilder.driving.envs.gaps.unsafe_at_decision`: a lane change
    (``offset`` -1 or +1) is unsafe when its target lane ``relative_to + offset`` is off the
    road or a bumper gap there (body overlap) is below ``min_gap``; ``offset`` 0 (IDLE and
    the other commands) is never unsafe. ``offset`` and ``relative_to`` may be traced.

    Args:
      gaps: :func:`lane_gaps` of the scene at the moment of decision (one scene: vmap for a
        batch).
      offset: the command's :attr:`~mpcbuilder.driving.commands.Command.lane_offset`.
      relative_to: the lane the command is relative to (the host's ``current_lane``, by
        default the ego's closest lane).
      min_gap: the bumper-gap threshold [m] (5 m = ``d_safe^acc`` - car length).

    Returns:
      A bool array: True for an unsafe lane-change decision.

    Example:
      >>> p = Perceived(ego=jnp.array([0.0, 4.0, 0.0, 25.0]),
      ...               vehicles=jnp.array([[3.0, 0.0, 25.0, 0.0]]),
      ...               valid=jnp.array([True]), lane_centers=jnp.array([0.0, 4.0, 8.0]))
      >>> g = lane_gaps(p)
      >>> [bool(unsafe_at_decision(g, offset, 1)) for offset in (-1, 0, 1)]
      [True, False, False]
      >>> bool(unsafe_at_decision(g, 1, 2))  # off the road
      True
    """
    n_lanes = gaps.front.shape[-1]
    offset, relative_to = jnp.asarray(offset), jnp.asarray(relative_to)
    target = relative_to + offset
    on_road = (target >= 0) & (target < n_lanes)
    lane = jnp.clip(target, 0, n_lanes - 1)
    safe = jnp.minimum(gaps.front[lane], gaps.rear[lane]) >= min_gap  # NaN: unsafe, as on the host
    return (offset != 0) & ~(on_road & safe)
