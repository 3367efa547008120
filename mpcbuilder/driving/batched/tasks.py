"""A task as integer arrays: :class:`TaskArrays` (the batched assigner's task input).

A host :class:`~mpcbuilder.driving.tasks.Task` is a command and a lane; what the assigner
reads of it is the lane (to keep, or to change into) and whether it is a lane change. As
arrays, a batch of episodes in different tasks is one pytree, and a task switch is a
change of numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from mpcbuilder._pytree import pytree_dataclass
from mpcbuilder.driving.tasks import Task

__all__ = ["TaskArrays", "task_arrays"]

Array = Any


@pytree_dataclass
class TaskArrays:
    """What the assigner reads of a task (batch them with a leading axis).

    Attributes:
      lane: the lane to keep or to change into (int32).
      is_lane_change: a lane change (bool): ``LaneChange`` is the lateral primitive.
    """

    lane: Array
    is_lane_change: Array


def task_arrays(tasks: Task | Sequence[Task]) -> TaskArrays:
    """One task, or a sequence of them stacked on a leading axis, as arrays.

    Example:
      >>> from mpcbuilder.driving.commands import Command
      >>> t = task_arrays([Task.keep(1), Task(Command.LANE_LEFT, 0, 1)])
      >>> t.lane.tolist(), t.is_lane_change.tolist()
      ([1, 0], [False, True])
    """
    if isinstance(tasks, Task):
        return TaskArrays(np.int32(tasks.lane), np.bool_(tasks.is_lane_change))
    return TaskArrays(
        np.array([t.lane for t in tasks], np.int32),
        np.array([t.is_lane_change for t in tasks], bool),
    )
