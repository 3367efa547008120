"""Symbolic task commands issued by the task planner (paper eq. 12 and Section V-B)."""

from __future__ import annotations

import enum


class Command(enum.StrEnum):
    """A task command. MPC methods use LANE_LEFT / IDLE / LANE_RIGHT; the PID baseline
    (highway-env's DiscreteMetaAction) also uses FASTER / SLOWER."""

    LANE_LEFT = "LANE_LEFT"
    IDLE = "IDLE"
    LANE_RIGHT = "LANE_RIGHT"
    FASTER = "FASTER"
    SLOWER = "SLOWER"

    @property
    def is_lane_change(self) -> bool:
        return self in (Command.LANE_LEFT, Command.LANE_RIGHT)

    @property
    def lane_offset(self) -> int:
        """-1 for LANE_LEFT (towards lane 0), +1 for LANE_RIGHT, 0 otherwise."""
        return {Command.LANE_LEFT: -1, Command.LANE_RIGHT: 1}.get(self, 0)

    @classmethod
    def parse(cls, text: str) -> Command:
        """Parse a command name (case-insensitive); raises ValueError if unknown."""
        try:
            return cls(text.strip().upper())
        except ValueError:
            names = [c.value for c in cls]
            raise ValueError(f"unknown command {text!r}; expected one of {names}") from None


#: The command set of the MPC methods (paper eq. 12).
MPC_COMMANDS = (Command.LANE_LEFT, Command.IDLE, Command.LANE_RIGHT)
#: The command set of the LVLM2PID baseline (paper eq. 13).
PID_COMMANDS = MPC_COMMANDS + (Command.FASTER, Command.SLOWER)
