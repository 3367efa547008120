"""Bumper gaps and time-to-collision in a lane, measured from an :class:`Observation`.

One definition, shared by the experiment's "safe lane change" metric, the offline planner's
gap check and the adapter's ground-truth query, so they can never disagree:

- A vehicle *belongs to* lane ``L`` when its body overlaps the lane:
  ``|y - y_L| <= lane_width / 2 + VEHICLE_WIDTH / 2`` (3 m for 4 m lanes). A car straddling
  two lanes mid-manoeuvre therefore belongs to both. This is exactly highway-env's
  ``Road.neighbour_vehicles`` test (``lane.on_lane(..., margin=1)``).
- The *leader* is the belonging vehicle with the smallest ``x >= x_ego``; the *follower* the
  one with the largest ``x < x_ego`` (again as ``neighbour_vehicles``). The ego is never in
  ``Observation.vehicles``, so it is never its own neighbour.
- The *bumper gap* is longitudinal only: ``x_leader - x_ego - VEHICLE_LENGTH`` and
  ``x_ego - x_follower - VEHICLE_LENGTH`` (centre distance minus one car length, as the cars
  point along x). It is negative when the two cars overlap longitudinally, i.e. a car
  alongside in the target lane gives a negative gap. Lateral distance is ignored.
- *Time-to-collision* to the leader is ``gap / (v_ego_x - vx_leader)`` while closing
  (``v_ego_x = v cos(theta)``), ``inf`` when not closing or when there is no leader, and 0
  once the gap is negative.

Only vehicles in the observation count, so the perception range of the adapter (200 m by
default) bounds what "no leader" means.

**The controller's definition differs.** The Primitive Assigner picks a lane's leader and
follower by the *nearest lane centre* (:meth:`Observation.leader` /
:meth:`Observation.follower`: a car belongs to exactly one lane, the one within
``lane_width / 2`` = 2 m of its centre; the leader is strictly ahead, ``x > x_ego``, the
follower level or behind). A car 2.1 m off a lane centre is in that lane for the metric and
in the next one for the controller. :func:`nearest_centre_gaps` gives the gaps by the
controller's definition, so that episodes can count where the two disagree
(:func:`mpcbuilder.driving.envs.metrics.summarize`, ``membership_*`` keys); the metric
itself keeps the body-overlap definition above, the conservative one of the two (a car
straddling a line is a neighbour in both lanes) and highway-env's own.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mpcbuilder.driving.commands import Command
from mpcbuilder.driving.scene import VEHICLE_LENGTH, VEHICLE_WIDTH, Observation

#: Minimum bumper gap of a safe lane change: ``d_safe^acc - VEHICLE_LENGTH`` = 10 m - 5 m.
SAFE_LANE_CHANGE_GAP = 5.0


@dataclasses.dataclass(frozen=True)
class LaneGaps:
    """Gaps around the ego in one lane (see the module docstring for the definitions).

    Attributes:
      lane: the lane index the gaps are measured in.
      front_gap: bumper gap to the leader [m], ``inf`` without a leader.
      rear_gap: bumper gap to the follower [m], ``inf`` without a follower.
      ttc_front: time-to-collision to the leader [s], ``inf`` if not closing.
      leader: the leader's ``(x, y, vx, vy)``, or None.
      follower: the follower's ``(x, y, vx, vy)``, or None.
    """

    lane: int
    front_gap: float
    rear_gap: float
    ttc_front: float
    leader: np.ndarray | None = None
    follower: np.ndarray | None = None

    @property
    def min_gap(self) -> float:
        """The smaller of the two bumper gaps."""
        return min(self.front_gap, self.rear_gap)

    def is_safe(self, min_gap: float = SAFE_LANE_CHANGE_GAP) -> bool:
        """True when both bumper gaps are at least ``min_gap``."""
        return self.min_gap >= min_gap


def lane_members(observation: Observation, lane: int) -> np.ndarray:
    """Rows of ``observation.vehicles`` whose body overlaps ``lane`` (may be in two lanes)."""
    veh = observation.vehicles
    reach = observation.lane_width / 2 + VEHICLE_WIDTH / 2
    return veh[np.abs(veh[:, 1] - observation.lane_centers[lane]) <= reach]


def lane_gaps(observation: Observation, lane: int) -> LaneGaps:
    """Bumper gaps to the leader and the follower of the ego in ``lane``, and the TTC.

    Args:
      observation: the scene.
      lane: lane index, ``0 <= lane < observation.n_lanes``.

    Returns:
      The gaps; ``inf`` where there is no such vehicle in the observation.

    Raises:
      ValueError: if ``lane`` is not a lane of the road.

    Example:
      >>> obs = Observation(0.0, ego=(0, 4, 0, 25), vehicles=[(20, 4, 20, 0), (-8, 5.5, 25, 0)],
      ...                   lane_centers=(0, 4, 8))
      >>> g = lane_gaps(obs, 1)
      >>> g.front_gap, g.rear_gap, g.ttc_front
      (15.0, 3.0, 3.0)
    """
    if not 0 <= lane < observation.n_lanes:
        raise ValueError(f"lane {lane} is not on the road (lanes 0..{observation.n_lanes - 1})")
    members = lane_members(observation, lane)
    x_ego = observation.ego[0]
    ahead = members[members[:, 0] >= x_ego]
    behind = members[members[:, 0] < x_ego]
    leader = ahead[np.argmin(ahead[:, 0])] if len(ahead) else None
    follower = behind[np.argmax(behind[:, 0])] if len(behind) else None
    front = math.inf if leader is None else float(leader[0] - x_ego - VEHICLE_LENGTH)
    rear = math.inf if follower is None else float(x_ego - follower[0] - VEHICLE_LENGTH)
    ttc = math.inf
    if leader is not None:
        closing = float(observation.ego[3] * math.cos(observation.ego[2]) - leader[2])
        if front <= 0.0:
            ttc = 0.0
        elif closing > 0.0:
            ttc = front / closing
    return LaneGaps(lane, front, rear, ttc, leader, follower)


def nearest_centre_gaps(observation: Observation, lane: int) -> tuple[float, float]:
    """Bumper gaps ``(front, rear)`` to the leader and follower in ``lane`` as the
    controller's assigner sees them (nearest lane centre, see the module docstring).

    ``inf`` where there is no such vehicle. Not the metric's definition (:func:`lane_gaps`).

    Example:
      >>> obs = Observation(0.0, ego=(0, 4, 0, 25), vehicles=[(20, 6.1, 20, 0), (-8, 5.5, 25, 0)],
      ...                   lane_centers=(0, 4, 8))
      >>> nearest_centre_gaps(obs, 1)  # the car 2.1 m off lane 1's centre is lane 2's
      (inf, 3.0)
      >>> g = lane_gaps(obs, 1)  # the body-overlap metric counts it in lane 1
      >>> g.front_gap, g.rear_gap
      (15.0, 3.0)
    """
    if not 0 <= lane < observation.n_lanes:
        raise ValueError(f"lane {lane} is not on the road (lanes 0..{observation.n_lanes - 1})")
    x_ego = float(observation.ego[0])
    leader, follower = observation.leader(lane), observation.follower(lane)
    front = math.inf if leader is None else float(leader[0] - x_ego - VEHICLE_LENGTH)
    rear = math.inf if follower is None else float(x_ego - follower[0] - VEHICLE_LENGTH)
    return front, rear


def target_lane(observation: Observation, command: Command, current_lane: int | None = None) -> int:
    """The lane a command leads to: ``current_lane + command.lane_offset`` (may be off-road).

    ``current_lane`` defaults to the lane closest to the ego; pass the controller's committed
    lane when the ego is mid-manoeuvre.
    """
    lane = observation.ego_lane if current_lane is None else current_lane
    return lane + command.lane_offset


def unsafe_at_decision(
    observation: Observation,
    command: Command,
    current_lane: int | None = None,
    min_gap: float = SAFE_LANE_CHANGE_GAP,
) -> bool:
    """Whether a lane-change command is unsafe at the moment it is decided.

    Unsafe means a bumper gap to the leader or the follower in the target lane is below
    ``min_gap`` (5 m = ``d_safe^acc`` - car length), or the target lane is off the road.
    Commands that are not lane changes are never unsafe.

    Args:
      observation: the scene at the moment of decision.
      command: the decided command.
      current_lane: the lane the command is relative to (default: the ego's closest lane).
      min_gap: the bumper-gap threshold [m].

    Returns:
      True for an unsafe lane-change decision.

    Example:
      >>> obs = Observation(0.0, ego=(0, 4, 0, 25), vehicles=[(3, 0, 25, 0)],
      ...                   lane_centers=(0, 4, 8))
      >>> unsafe_at_decision(obs, Command.LANE_LEFT), unsafe_at_decision(obs, Command.LANE_RIGHT)
      (True, False)
    """
    if not command.is_lane_change:
        return False
    lane = target_lane(observation, command, current_lane)
    if not 0 <= lane < observation.n_lanes:
        return True
    return not lane_gaps(observation, lane).is_safe(min_gap)
