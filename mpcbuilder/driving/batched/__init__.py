"""MPC Builder's assigner and composer as pure JAX: one OCP structure for every task.

From a JAX traffic scene (:mod:`mpcbuilder.driving.traffic`) to the superset OCP
``ego ⊕ OneOf(LaneKeep, LaneChange) ⊕ OneOf(ConstantSpeed, AdaptiveCruise) ⊕
SurroundingVehicles`` whose chosen options are exactly what the host's
:class:`~mpcbuilder.driving.HighwayAssigner` and :class:`~mpcbuilder.driving.Composer`
build, so that a batch of episodes in different tasks is one compiled, vmapped program
(issue #16). One concept per module: :mod:`~.observe` (the observation arrays),
:mod:`~.neighbours` (lane membership, leader, follower), :mod:`~.tasks` (a task as
arrays), :mod:`~.templates` (the assigner's and composer's settings as a pytree),
:mod:`~.assign` (the rules), :mod:`~.gaps` (the metric's bumper gaps and TTC in every
lane, and the lane-change verdict at decision), :mod:`~.clearance` (the near-miss distance
between bodies). Design and what is exact:
``docs/design/batched_builder.md``.
"""

from mpcbuilder.driving.batched.assign import (
    LATERAL,
    LONGITUDINAL,
    assign,
    assign_batch,
    assign_target_lane,
    lateral,
    longitudinal,
    safety,
)
from mpcbuilder.driving.batched.clearance import body_clearance
from mpcbuilder.driving.batched.gaps import (
    LaneGapArrays,
    lane_gaps,
    nearest_centre_gaps,
    unsafe_at_decision,
)
from mpcbuilder.driving.batched.neighbours import follower, lane_of, leader
from mpcbuilder.driving.batched.observe import Perceived, observe
from mpcbuilder.driving.batched.tasks import TaskArrays, task_arrays
from mpcbuilder.driving.batched.templates import Templates, templates

__all__ = [
    "LATERAL",
    "LONGITUDINAL",
    "LaneGapArrays",
    "Perceived",
    "TaskArrays",
    "Templates",
    "assign",
    "assign_batch",
    "assign_target_lane",
    "body_clearance",
    "follower",
    "lane_gaps",
    "lane_of",
    "lateral",
    "leader",
    "longitudinal",
    "nearest_centre_gaps",
    "observe",
    "safety",
    "task_arrays",
    "templates",
    "unsafe_at_decision",
]
