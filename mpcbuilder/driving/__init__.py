"""The paper's application of the algebra: driving on a multi-lane highway.

Everything here knows about lanes, vehicles and commands, and uses the core
(:mod:`mpcbuilder`) without the core ever using it: the planner's :class:`Command`, what
MPC Builder answers (:class:`Feedback`, :class:`SwitchStatus`), the observed
:class:`Observation`, the tasks, the :class:`HighwayAssigner` (command → Table I
primitives), the :class:`Composer` (primitives → OCP), the per-command feasibility menu,
:class:`MPCBuilder` itself, and the highway-env loop in :mod:`mpcbuilder.driving.envs`.
"""

from mpcbuilder.driving.assigner import Assigner, Assignment, HighwayAssigner
from mpcbuilder.driving.builder import MPCBuilder
from mpcbuilder.driving.commands import Command
from mpcbuilder.driving.composer import Composer
from mpcbuilder.driving.feedback import Feedback, SwitchStatus
from mpcbuilder.driving.menu import MenuEntry, Verdict
from mpcbuilder.driving.scene import Observation
from mpcbuilder.driving.step_report import AbortCheck, BuilderStats, StepReport
from mpcbuilder.driving.tasks import Task

__all__ = [
    "AbortCheck",
    "Assigner",
    "Assignment",
    "BuilderStats",
    "Command",
    "Composer",
    "Feedback",
    "HighwayAssigner",
    "MPCBuilder",
    "MenuEntry",
    "Observation",
    "StepReport",
    "SwitchStatus",
    "Task",
    "Verdict",
]
