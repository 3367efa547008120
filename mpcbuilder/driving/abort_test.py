"""The lesser-evil abort test of a lane change under way (beyond the paper).

A lane change being executed can turn infeasible before the ego has left its origin lane
(a car closing in the target lane, a gap that shut). With the switcher's ``lesser_evil``
rule, :class:`~mpcbuilder.driving.MPCBuilder` goes back to keeping the origin lane only
when that is strictly better: when "keep the origin lane" fails the same check by less
than the lane change does. The switch into a lane change is taken when it is no worse
than keeping the lane, and the abort only when going back is strictly better, so the two
never alternate. :class:`AbortTest` holds the test's options and runs it on the host; the
in-graph loop's is :mod:`mpcbuilder.driving.closed_loop.control` (the same decisions,
``tests/closed_loop``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from mpcbuilder.driving.assigner import Assigner
from mpcbuilder.driving.composer import Composer
from mpcbuilder.driving.scene import Observation
from mpcbuilder.driving.step_report import AbortCheck
from mpcbuilder.driving.tasks import Task
from mpcbuilder.feasibility import check_feasibility
from mpcbuilder.ocp import OCP
from mpcbuilder.primitives import SurroundingVehicles
from mpcbuilder.switcher import SwitchResult
from mpcbuilder.trajectory import as_previous_inputs

__all__ = ["AbortTest"]


@dataclasses.dataclass(frozen=True)
class AbortTest:
    """The abort test's ingredients and options (see :class:`~mpcbuilder.driving.MPCBuilder`).

    Attributes:
      assigner, composer, solver: the builder's.
      solves_keep: check "keep the origin lane" with a plan solved for it (one more solve
        from the step's solver state, discarded after the check) instead of the lane
        change's inputs, which steer into the other lane and so fail "keep" by as much.
      only_for_target_lane: a lane change that fails only on what keeping the origin lane
        shares (its longitudinal primitive, the vehicles in the origin lane: a leader
        braking ahead, which leaving the lane escapes) goes on; the lane change is first
        checked, with the same inputs, on its lateral primitive and the vehicles outside
        the origin lane alone.
    """

    assigner: Assigner
    composer: Composer
    solver: Any
    solves_keep: bool = False
    only_for_target_lane: bool = False

    def check(
        self, task: Task, res: SwitchResult, obs: Observation, x0: dict, solver_state: Any
    ) -> AbortCheck:
        """The test for the lane change ``task`` whose step ``res`` failed its check.

        Args:
          task: the lane change being executed.
          res: the switcher's result of this step (its ``feasibility`` is the lane
            change's check).
          obs, x0: this step's observation and ego state.
          solver_state: the solver's state before this step (the inputs ``res`` checked).
        """
        keep = self.composer(self.assigner.assign(Task.keep(task.origin), obs))
        inputs = solver_state.nominal
        lateral_ok = None
        if self.only_for_target_lane:
            alone = self.target_lane_ocp(task, obs)
            lateral_ok = bool(check_feasibility(alone, x0, inputs, solver_state.u_prev).feasible)
        if self.solves_keep:
            result, _ = self.solver.step(keep, solver_state, x0)
            inputs = as_previous_inputs(result.nominal)
        back = check_feasibility(keep, x0, inputs, solver_state.u_prev)
        lane_change, keep_excess = float(res.feasibility.excess), float(back.excess)
        worse = not bool(back.feasible) and keep_excess >= lane_change
        return AbortCheck(lane_change, keep_excess, not (worse or bool(lateral_ok)), lateral_ok)

    def target_lane_ocp(self, task: Task, obs: Observation) -> OCP:
        """The lane change ``task`` on what keeping its origin lane does not share: its
        lateral primitive and the surrounding vehicles outside the origin lane."""
        a = self.assigner.assign(task, obs)
        safety = tuple(
            dataclasses.replace(p, active=p.active & (obs.lane_of(p.y) != task.origin))
            if isinstance(p, SurroundingVehicles)
            else p
            for p in a.safety
        )
        return self.composer.of(a.lateral, *safety)
