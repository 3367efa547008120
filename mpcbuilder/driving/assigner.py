"""The Primitive Assigner (paper Section V-A): which primitives, with which numbers.

From a :class:`~mpcbuilder.driving.tasks.Task` and an
:class:`~mpcbuilder.driving.scene.Observation` the assigner selects

* the lateral primitive: IDLE → :class:`LaneKeep` in the task's lane, lane change →
  :class:`LaneChange` to the target lane, with the target lane's leader and follower as
  its gap vehicles;
* the longitudinal primitive: :class:`AdaptiveCruise` when the leader in the ego's lane is
  within ``2 * d_acc`` (with ACC's speed-dependent target gap, ``d_acc + time_gap * v``),
  else :class:`ConstantSpeed`; the leader at constant speed, or optionally at its
  measured braking (``predict_leader_braking``);
* the safety primitive: the nearest vehicles, up to ``n_slots`` (the paper: 6), in fixed
  slots with an activity mask, so the structure does not depend on the traffic.

The rules are one object with one method (:meth:`HighwayAssigner.assign`); a user swaps
in their own by passing any object with that method to :class:`~mpcbuilder.driving.MPCBuilder`.
Primitive weights and bounds come from template primitives given at construction; only
the numbers of the moment are filled in.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol

import numpy as np

from mpcbuilder.driving.scene import Observation
from mpcbuilder.driving.tasks import Task
from mpcbuilder.primitive import Primitive
from mpcbuilder.primitives import (
    AdaptiveCruise,
    ConstantSpeed,
    LaneChange,
    LaneKeep,
    SurroundingVehicles,
)


@dataclasses.dataclass(frozen=True)
class Assignment:
    """The primitives selected for one task at one instant (ego dynamics excluded)."""

    lateral: Primitive
    longitudinal: Primitive
    safety: tuple[Primitive, ...]

    def primitives(self) -> tuple[Primitive, ...]:
        return (self.lateral, self.longitudinal, *self.safety)


class Assigner(Protocol):
    """Anything that assigns primitives to a task; see :class:`HighwayAssigner`."""

    def assign(self, task: Task, obs: Observation) -> Assignment: ...


@dataclasses.dataclass(frozen=True)
class HighwayAssigner:
    """The paper's rule-based assigner for highway driving.

    Attributes:
      lane_keep, lane_change, constant_speed, adaptive_cruise, vehicles: template
        primitives carrying the weights, bounds and safety distances (their position
        fields are overwritten at every step). ``vehicles.n_slots`` fixes the slot count.
      perception_range: vehicles farther than this from the ego [m] are ignored, default 60
        (MPPI's 1 s horizon covers ~30 m; 60 m keeps a margin for closing speeds).
      engage_at_safe_distance: the ACC takes over from constant speed when the ego lane's
        leader is within ``max(2 d_ref, d_safe + d_ref)`` (centre to centre) instead of
        ``2 d_ref``, with ``d_ref = d_acc + time_gap * v`` and ``d_safe`` the ACC's
        safety distance now (:meth:`AdaptiveCruise.safety_distance`): a safety distance
        longer than the reach (a fast ego behind a slow queue, a leader allowed to brake)
        would otherwise be violated at the first step the ACC sees it. Default False
        (the paper's rule, ``2 d_ref``).
      predict_leader_braking: the ACC predicts its leader at the leader's measured
        braking, ``a_lead = min(0, a)`` from :attr:`Observation.accelerations` (held until
        the leader stops, see :class:`AdaptiveCruise`), instead of at constant speed. Only
        braking is trusted: a measured acceleration held over the horizon would predict a
        leader farther ahead than it may be. Default False (Table I's constant-speed
        leader); True needs observations that carry accelerations.
      task_lane_leader: for a task that keeps a lane other than the ego's nearest (the
        ego across the line, on its way back from an evasion), the ACC follows whichever
        of the two lanes' leaders is nearer (:meth:`leader_lane`). Default False (the
        ego's lane only: a keep-lane task then holds no distance to its own lane's
        leader while the ego's centre is past the line, and can return right behind it).
        On the highway at scale it did worse than the default (``docs/at_scale.md``).
    """

    lane_keep: LaneKeep = dataclasses.field(default_factory=LaneKeep)
    lane_change: LaneChange = dataclasses.field(default_factory=LaneChange)
    constant_speed: ConstantSpeed = dataclasses.field(default_factory=ConstantSpeed)
    adaptive_cruise: AdaptiveCruise = dataclasses.field(default_factory=AdaptiveCruise)
    vehicles: SurroundingVehicles = dataclasses.field(default_factory=SurroundingVehicles)
    perception_range: float = 60.0
    engage_at_safe_distance: bool = False
    predict_leader_braking: bool = False
    task_lane_leader: bool = False

    def assign(self, task: Task, obs: Observation) -> Assignment:
        """Select and parameterise the primitives for ``task`` now."""
        return Assignment(
            self.lateral(task, obs), self.longitudinal(obs, task), (self.safety(obs),)
        )

    def lateral(self, task: Task, obs: Observation) -> Primitive:
        y_ref = float(obs.lane_centers[task.lane])
        if not task.is_lane_change:
            return dataclasses.replace(self.lane_keep, y_ref=y_ref)
        n = self.lane_change.n_gap
        gap_x, gap_v, active = np.zeros(n), np.zeros(n), np.zeros(n, bool)
        for i, veh in enumerate((obs.leader(task.lane), obs.follower(task.lane))[:n]):
            if veh is not None:
                gap_x[i], gap_v[i], active[i] = veh[0], veh[2], True
        return dataclasses.replace(
            self.lane_change, y_ref=y_ref, gap_x=gap_x, gap_v=gap_v, gap_active=active
        )

    def leader_lane(self, obs: Observation, task: Task | None = None) -> int:
        """The lane whose leader the ACC follows: the ego's nearest lane, or, with
        :attr:`task_lane_leader` and a ``task`` keeping another lane, that lane when its
        leader is strictly nearer (or the ego's lane has none)."""
        lane = obs.ego_lane
        if not self.task_lane_leader or task is None or task.is_lane_change or task.lane == lane:
            return lane
        own, kept = obs.leader(lane), obs.leader(task.lane)
        if kept is not None and (own is None or kept[0] < own[0]):
            return task.lane
        return lane

    def longitudinal(self, obs: Observation, task: Task | None = None) -> Primitive:
        """The ACC behind the leader of :meth:`leader_lane` when it is within reach, else
        constant speed (``task`` matters only with :attr:`task_lane_leader`)."""
        lane = self.leader_lane(obs, task)
        leader = obs.leader(lane)
        acc = self.adaptive_cruise
        d_ref = float(acc.d_acc) + float(acc.time_gap) * float(obs.ego[3])
        if leader is None:
            return self.constant_speed
        gap, reach = leader[0] - obs.ego[0], 2.0 * d_ref
        if self.engage_at_safe_distance and gap > reach:  # only then can it matter
            safe = float(acc.safety_distance(np.float64(obs.ego[3]), np.float64(leader[2])))
            reach = max(reach, safe + d_ref)
        if gap > reach:
            return self.constant_speed
        acc = dataclasses.replace(acc, x_lead=float(leader[0]), v_lead=float(leader[2]))
        if self.predict_leader_braking:
            acc = dataclasses.replace(acc, a_lead=min(0.0, obs.leader_acceleration(lane)))
        return acc

    def safety(self, obs: Observation) -> SurroundingVehicles:
        n = self.vehicles.n_slots
        cols = np.zeros((4, n))
        active = np.zeros(n, bool)
        if len(obs.vehicles) and n:
            d = np.hypot(obs.vehicles[:, 0] - obs.ego[0], obs.vehicles[:, 1] - obs.ego[1])
            order = np.argsort(d, kind="stable")
            order = order[d[order] <= self.perception_range][:n]
            cols[:, : len(order)] = obs.vehicles[order].T
            active[: len(order)] = True
        x, y, vx, vy = cols
        return dataclasses.replace(self.vehicles, x=x, y=y, vx=vx, vy=vy, active=active)
