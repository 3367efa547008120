"""What MPC Builder tells its caller (and the planner) about a command."""

from __future__ import annotations

import dataclasses
import enum

from mpcbuilder.driving.commands import Command
from mpcbuilder.report import Violation


class SwitchStatus(enum.StrEnum):
    """Outcome of the MPC Switcher for the commanded task (Algorithm 2).

    The members' order is the episode logs' status codes (0 feasible, 1 assisted,
    2 rejected, 3 infeasible): append, never reorder."""

    FEASIBLE = "feasible"  # the target OCP passed the check and is being solved
    ASSISTED = "assisted"  # the iOCP is steering towards the target's feasible set
    REJECTED = "rejected"  # n_max iOCP steps passed: reverted to the previous OCP
    # No switch pending: the task being executed failed its check and is solved as it is
    # (after n_max steps of iOCP(O, O), or at once with self_iocp=False). A step's status
    # only: the planner's feedback is about its commands, never this.
    INFEASIBLE = "infeasible"


@dataclasses.dataclass(frozen=True)
class Feedback:
    """Feasibility feedback for the last command, for the task planner (Section IV-B).

    Attributes:
      command: the command this feedback is about.
      status: feasible, assisted or rejected.
      iocp_steps: consecutive iOCP steps so far (assisted) or used before rejection.
      violation: the structured reason when the target was infeasible, else None.
    """

    command: Command
    status: SwitchStatus
    iocp_steps: int = 0
    violation: Violation | None = None

    def describe(self) -> str:
        text = f"{self.command.value}: {self.status.value}"
        if self.status is SwitchStatus.ASSISTED:
            text += f" (intermediate OCP for {self.iocp_steps} steps)"
        if self.violation is not None:
            text += f"; {self.violation.describe()}"
        return text
