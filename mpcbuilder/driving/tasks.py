"""A task: what MPC Builder is asked to do, independent of the numbers of the moment.

A :class:`Task` is a command plus the lane it refers to (the target lane of a lane change,
or the lane to keep). The same task re-instantiated with a new observation gives an OCP
with the same structure and new numbers; a different task is a task *switch*.
"""

from __future__ import annotations

import dataclasses

from mpcbuilder.driving.commands import Command


@dataclasses.dataclass(frozen=True)
class Task:
    """A task command resolved to a lane.

    Attributes:
      command: IDLE (keep ``lane``) or LANE_LEFT / LANE_RIGHT (change into ``lane``).
      lane: the lane index the task drives in or towards.
      origin: the lane a lane change starts from (equal to ``lane`` for IDLE).
    """

    command: Command
    lane: int
    origin: int

    @classmethod
    def keep(cls, lane: int) -> Task:
        return cls(Command.IDLE, lane, lane)

    @property
    def is_lane_change(self) -> bool:
        return self.command.is_lane_change

    def describe(self) -> str:
        if self.is_lane_change:
            return f"{self.command.value} lane {self.origin} -> {self.lane}"
        return f"IDLE in lane {self.lane}"


class TaskRefused(ValueError):
    """A command that cannot be turned into a task here (e.g. no lane to the left)."""


def resolve(command: Command, committed_lane: int, n_lanes: int) -> Task:
    """Turn a planner command into a task relative to the builder's committed lane.

    Raises:
      TaskRefused: for a lane change off the road, or a command MPC methods do not take
        (FASTER / SLOWER belong to the PID baseline).
    """
    if command is Command.IDLE:
        return Task.keep(committed_lane)
    if not command.is_lane_change:
        raise TaskRefused(f"{command.value} is not an MPC task command")
    lane = committed_lane + command.lane_offset
    if not 0 <= lane < n_lanes:
        side = "left" if command.lane_offset < 0 else "right"
        raise TaskRefused(f"no lane to the {side} of lane {committed_lane}")
    return Task(command, lane, committed_lane)
