"""The feasibility menu: every command a planner may give, checked before it decides.

Beyond the paper, opt-in. The paper's planner learns that a command was infeasible only
after asking for it (MPC Builder's feedback, Section IV-B). With a menu, MPC Builder
checks each candidate command's target OCP with the same feasibility check as the
switcher (eq. 15), all of them in one compiled call, and the planner reads which are
feasible right now and, for the others, the structured reason.

:class:`MenuEntry` is one command's verdict; :func:`check_all` is the compiled part (a
tuple of OCPs, one dispatch); :func:`menu_for` builds the OCPs of a builder's commands from
an observation and calls it (:meth:`mpcbuilder.driving.MPCBuilder.feasibility_menu`).
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Mapping, Sequence
from typing import Any

from mpcbuilder.driving.commands import Command
from mpcbuilder.driving.tasks import Task, TaskRefused, resolve
from mpcbuilder.feasibility import Feasibility, check_feasibility
from mpcbuilder.jit_cache import StructureCache
from mpcbuilder.ocp import OCP
from mpcbuilder.primitive import Array
from mpcbuilder.report import Violation


class Verdict(enum.Enum):
    """What MPC Builder would do with a command right now."""

    FEASIBLE = "feasible"  # switched to at once
    INFEASIBLE = "infeasible"  # the iOCP would have to assist, or it would be rejected
    REFUSED = "refused"  # no such lane: it cannot be turned into a task at all
    CONTINUES = "continues"  # repeats the lane change in progress


@dataclasses.dataclass(frozen=True)
class MenuEntry:
    """One command of the menu.

    Attributes:
      command: the command.
      verdict: see :class:`Verdict`.
      violation: why it is infeasible (the first violated constraint), else None.
      reason: why it is refused, else "".
    """

    command: Command
    verdict: Verdict
    violation: Violation | None = None
    reason: str = ""

    def describe(self) -> str:
        """One line for a prompt, e.g. ``LANE_LEFT: infeasible (inequality constraint
        lane_change/gap[0] violated by 3.00 at horizon step 0)``."""
        text = f"{self.command.value}: {self.verdict.value}"
        if self.violation is not None:
            text += f" ({self.violation.describe()})"
        elif self.reason:
            text += f" ({self.reason})"
        return text


def check_all(
    ocps: Sequence[OCP], x0: Mapping[str, Any], previous_inputs: Array, u_prev: Array
) -> tuple[Feasibility, ...]:
    """:func:`mpcbuilder.feasibility.check_feasibility` for each OCP, as one program
    (jit it through a :class:`mpcbuilder.jit_cache.StructureCache`: one compilation per
    tuple of structures)."""
    return tuple(check_feasibility(o, x0, previous_inputs, u_prev) for o in ocps)


_MENU_CHECK = StructureCache(check_all, maxsize=32, name="feasibility_menu")


def menu_for(builder: Any, obs: Any, commands: Sequence[Command]) -> tuple[MenuEntry, ...]:
    """:meth:`~mpcbuilder.driving.MPCBuilder.feasibility_menu` on the builder's public
    state: each command resolved as the builder's ``request`` would, and the checks of
    those with a target OCP in one compiled call."""
    entries: list[MenuEntry | None] = []
    checked: list[tuple[int, Task]] = []
    for i, command in enumerate(commands):
        if builder.continues(command, obs):
            entries.append(MenuEntry(command, Verdict.CONTINUES))
            continue
        try:
            task = resolve(command, builder.task.lane, obs.n_lanes)
        except TaskRefused as err:
            entries.append(MenuEntry(command, Verdict.REFUSED, reason=str(err)))
            continue
        entries.append(None)
        checked.append((i, task))
    if checked:
        ocps = tuple(builder.composer(builder.assigner.assign(t, obs)) for _, t in checked)
        state = builder.solver_state
        results = _MENU_CHECK(ocps, obs.ego_state(), state.nominal, state.u_prev)
        for (i, _), ocp, feas in zip(checked, ocps, results, strict=True):
            violation = feas.violation(ocp)
            verdict = Verdict.FEASIBLE if violation is None else Verdict.INFEASIBLE
            entries[i] = MenuEntry(commands[i], verdict, violation)
    return tuple(e for e in entries if e is not None)
