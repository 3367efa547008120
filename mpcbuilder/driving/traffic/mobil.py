"""Lane changes of highway-env's ``IDMVehicle``: MOBIL and the abort test.

``IDMVehicle.change_lane_policy`` (every frame, for every NPC that is not crashed):

- **During a change** (current lane != target lane): abort it (target := current lane) if
  some other ``ControlledVehicle`` ``v`` not on my target lane is heading for it too
  (``v.target_lane == my target``) and is ahead within my desired gap: ``0 < x_v - x <
  d*(me behind v)``. The timer is not reset.
- **Otherwise**, only when ``timer > LANE_CHANGE_DELAY = 1 s`` (strictly): reset the timer
  to 0 and, for the side lanes (left, then right; the right one wins when both pass) that
  are reachable (``|y - y_lane| <= 2 width``) while ``|v| >= 1``, ask MOBIL:
  the new follower must not be made to brake harder than 2 m/s^2 (IDM with me as its
  leader), and my own gain ``a(me behind the new leader) - a(me behind the old leader)``
  must reach ``LANE_CHANGE_MIN_ACC_GAIN = 0.2``. ``POLITENESS = 0`` multiplies the
  others' gains, which are finite, so the port leaves that term out (adding ``+-0`` to
  a nonzero number changes nothing).

Everything reads the positions of the frame's start, which ``act`` does not change, so
MOBIL is evaluated for every vehicle and both side lanes at once and masked. The one order
effect is the abort test: it reads other vehicles' ``target_lane_index``, which vehicles
earlier in the list may have changed in this very frame (by MOBIL or by their own
abort). The port solves that triangular dependency without a sequential loop: it iterates
"abort_i from the frame's new targets of j < i and the old targets of j > i" from "nobody
aborts" until the abort set stops changing. The fixed point is unique (vehicle i depends
only on vehicles before it), so the result equals highway-env's loop exactly; it takes two
evaluations unless aborts chain.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from mpcbuilder.driving.traffic.idm import acceleration, desired_gap
from mpcbuilder.driving.traffic.lanes import neighbours
from mpcbuilder.driving.traffic.scene import Road, Scene

__all__ = [
    "LANE_CHANGE_DELAY",
    "LANE_CHANGE_MAX_BRAKING_IMPOSED",
    "LANE_CHANGE_MIN_ACC_GAIN",
    "LaneDecision",
    "lane_change_policy",
    "mobil",
]

Array = Any

#: ``IDMVehicle`` lane-change constants (highway-env 1.12).
LANE_CHANGE_MIN_ACC_GAIN = 0.2
LANE_CHANGE_MAX_BRAKING_IMPOSED = 2.0
LANE_CHANGE_DELAY = 1.0


class LaneDecision(NamedTuple):
    """What ``change_lane_policy`` decided this frame, per slot.

    Attributes:
      target_lane: the new target lanes (int32).
      timer: the lane-change clocks after the decision (0 where MOBIL was evaluated).
      lane_change: MOBIL started a lane change.
      abort: a lane change was aborted.
    """

    target_lane: Array
    timer: Array
    lane_change: Array
    abort: Array


def mobil(scene: Scene, road: Road, lane: Array, old_front: Array) -> Array:
    """Whether MOBIL recommends moving each vehicle to ``lane`` (``IDMVehicle.mobil``).

    Args:
      scene: the scene.
      road: the road.
      lane: ``(N,)`` candidate lane per vehicle (valid lane indices).
      old_front: ``(N,)`` each vehicle's front car on its current lane (-1 for none).

    Returns:
      ``(N,)`` bool: safe for the new follower and worth at least the minimum gain.
    """
    me = jnp.arange(scene.n)
    new_front, new_rear = neighbours(scene, road, lane)
    delta = scene.delta
    follower_pred = acceleration(scene, road, delta, new_rear, me)
    safe = ~(follower_pred < -LANE_CHANGE_MAX_BRAKING_IMPOSED)
    self_pred = acceleration(scene, road, delta, me, new_front)
    self_now = acceleration(scene, road, delta, me, old_front)
    return safe & ~(self_pred - self_now < LANE_CHANGE_MIN_ACC_GAIN)


def _reachable(scene: Scene, road: Road, lane: Array) -> Array:
    valid = (lane >= 0) & (lane < road.n_lanes)
    lat = scene.y - road.lane_y[jnp.clip(lane, 0, road.n_lanes - 1)]
    close = (jnp.abs(lat) <= 2 * road.width) & (0 <= scene.x) & (scene.x < road.length + 5.0)
    return valid & close


def lane_change_policy(scene: Scene, road: Road) -> LaneDecision:
    """``change_lane_policy`` of every NPC, in one frame, with highway-env's list order.

    Args:
      scene: the scene at the start of the frame.
      road: the road.

    Returns:
      The :class:`LaneDecision`.
    """
    n = scene.n
    idx = jnp.arange(n)
    acting = scene.npc & scene.active & ~scene.crashed
    changing = acting & (scene.lane != scene.target_lane)
    due = acting & (scene.lane == scene.target_lane) & (scene.timer > LANE_CHANGE_DELAY)
    timer = jnp.where(due, jnp.zeros_like(scene.timer), scene.timer)

    old_front, _ = neighbours(scene, road, scene.lane)
    moving = ~(jnp.abs(scene.speed) < 1)
    target = scene.target_lane
    for side in (-1, 1):  # side_lanes: left first, so the right lane wins
        lane = scene.lane + side
        ok = due & moving & _reachable(scene, road, lane)
        ok = ok & mobil(scene, road, jnp.clip(lane, 0, road.n_lanes - 1), old_front)
        target = jnp.where(ok, lane, target)
    lane_change = target != scene.target_lane

    # The abort test: pairs (i, j) that count if j heads for i's target lane.
    follower, front = idx[:, None], idx[None, :]
    gap = scene.x[None, :] - scene.x[:, None]
    pair = (
        changing[:, None]
        & (follower != front)
        & (scene.npc & scene.active)[None, :]
        & (scene.lane[None, :] != scene.target_lane[:, None])
        & (0 < gap)
        & (gap < desired_gap(scene, follower, front))
    )
    earlier = front < follower

    def aborts(aborted: Array) -> Array:
        new_target = jnp.where(aborted, scene.lane, target)
        seen = jnp.where(earlier, new_target[None, :], scene.target_lane[None, :])
        return jnp.any(pair & (seen == scene.target_lane[:, None]), axis=1)

    def cond(carry: tuple[Array, Array]) -> Array:
        previous, current = carry
        return jnp.any(previous != current)

    def body(carry: tuple[Array, Array]) -> tuple[Array, Array]:
        return carry[1], aborts(carry[1])

    nobody = jnp.zeros(n, dtype=bool)
    _, abort = jax.lax.while_loop(cond, body, (nobody, aborts(nobody)))
    target = jnp.where(abort, scene.lane, target)
    return LaneDecision(target_lane=target, timer=timer, lane_change=lane_change, abort=abort)
