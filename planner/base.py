"""The task-planner interface: an observation and feedback in, a command out.

Every planner (the offline emulation, the OpenAI-compatible LVLM client, a replayed
recording, a user's own) implements :class:`Planner`. The control loop calls
``plan(observation, feedback)`` once per planning step; ``feedback`` is MPC Builder's
:class:`mpcbuilder.report.Feedback` about the previous command (None at the first step
and for methods without feedback).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol, runtime_checkable

from mpcbuilder.driving.commands import Command
from mpcbuilder.driving.feedback import Feedback
from mpcbuilder.driving.scene import Observation


@dataclasses.dataclass(frozen=True)
class Decision:
    """A planner's answer.

    Attributes:
      command: the task command.
      rationale: the planner's reasoning (free text), empty if none.
      fallback: True when the planner could not decide (timeout, bad output, ...) and
        returned "keep the current task"; ``rationale`` then says why.
      info: accounting (latency, tokens, retries, ...), planner-specific.
    """

    command: Command
    rationale: str = ""
    fallback: bool = False
    info: dict[str, Any] = dataclasses.field(default_factory=dict)


@runtime_checkable
class Planner(Protocol):
    """What the control loop needs from a task planner."""

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (clear memory, reseed randomness)."""

    def plan(self, observation: Observation, feedback: Feedback | None) -> Decision:
        """Decide the next task command."""


class FixedPlanner:
    """The same command at every plan: a planner whose decisions are known in advance
    (``FixedPlanner(Command.IDLE)`` drives a scene where the ego must keep its lane).

    Args:
      command: the command to return.
      rationale: the text every :class:`Decision` carries.
    """

    def __init__(self, command: Command, rationale: str = "fixed command"):
        if not isinstance(command, Command):
            raise TypeError(f"command must be a Command, got {command!r}")
        self.command = command
        self.rationale = rationale

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset: the answer does not depend on the episode."""

    def plan(self, observation: Observation, feedback: Feedback | None) -> Decision:
        return Decision(self.command, rationale=self.rationale)
