"""What MPC Builder reports: per control step (:class:`StepReport`) and per episode
(:class:`BuilderStats`, the lane-change requests and how they ended)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mpcbuilder.driving.feedback import SwitchStatus
from mpcbuilder.driving.tasks import Task
from mpcbuilder.report import Violation

#: A lane change counts as completed once the ego is this close to the target centre [m].
LANE_REACHED = 0.5


@dataclasses.dataclass(frozen=True)
class AbortCheck:
    """The lesser-evil abort test of a lane change that turned infeasible (one step).

    Attributes:
      lane_change_excess: the lane change's ``Feasibility.excess`` this step (the check
        of its own solve).
      keep_excess: keeping the origin lane's excess, checked with the lane change's
        inputs or, with ``abort_solves_keep``, with a plan solved for keeping the lane.
      aborted: whether the builder went back (keeping the lane strictly better and,
        with ``abort_only_for_target_lane``, the lane change failing on the target lane).
      lateral_feasible: with ``abort_only_for_target_lane``, whether the lane change
        passed the same check on what keeping the origin lane does not share (its lateral
        primitive and the vehicles outside the origin lane); None when not checked.
    """

    lane_change_excess: float
    keep_excess: float
    aborted: bool
    lateral_feasible: bool | None = None


@dataclasses.dataclass(frozen=True)
class StepReport:
    """What happened in one control step.

    Attributes:
      status: feasible / assisted / rejected for the commanded task this step; infeasible
        when no switch was pending and the task being executed was solved as it is though
        it failed its check (:class:`~mpcbuilder.driving.feedback.SwitchStatus`).
      task: the task being executed after this step (``O_prev`` of the next step).
      target: the commanded task.
      switching: True while a task switch is pending (target differs from the task).
      iocp_steps: consecutive iOCP steps so far.
      violation: why the commanded OCP was infeasible (None when it was feasible).
      path: predicted ego ``(x, y)`` over the horizon, ``(N + 1, 2)``.
      cost: MPPI cost of the solved OCP's new nominal sequence.
      latency_s: wall time of the whole step (assign + compose + check + solve).
      ess: MPPI's effective sample size this step (1: all the weight on one sample, whose
        noise is then the input applied; NaN for a solver without one).
      abort_check: the abort test's numbers on a step that ran it (a lane change under
        way turned infeasible before the ego left its lane, with ``lesser_evil``), else
        None.
    """

    status: SwitchStatus
    task: Task
    target: Task
    switching: bool
    iocp_steps: int
    violation: Violation | None
    path: np.ndarray
    cost: float
    latency_s: float
    ess: float = math.nan
    abort_check: AbortCheck | None = None


@dataclasses.dataclass
class BuilderStats:
    """Per-episode counts of lane-change requests and their outcome."""

    lane_change_requests: int = 0
    accepted_directly: int = 0
    assisted: int = 0
    rejected: int = 0
    refused: int = 0  # no such lane
    completed: int = 0
    aborted: int = 0  # accepted, then infeasible before the ego left its lane
    # lesser_evil only: an infeasible lane change taken because keeping the lane was worse,
    # and an abort not made because going back was worse than going on
    lesser_evil: int = 0
    abort_declined: int = 0
    # IDLE requested while a lane change was in progress: resolved as "keep the target
    # lane", which, once switched to, drops LaneChange's gap constraints and the abort path
    # for the rest of the manoeuvre (counted, not changed: issue #14, item 5).
    idle_in_lane_change: int = 0
