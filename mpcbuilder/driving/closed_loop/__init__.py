"""The paper's closed loop in one compiled program: traffic, MPC Builder and the planner
as pure JAX, ``lax.scan`` over an episode and ``vmap`` over episodes (issue #16).

One concept per module: :mod:`~.codes` (commands and statuses as integers),
:mod:`~.tasks` (the builder's task bookkeeping: requests, Algorithm 2's outcome, aborts),
:mod:`~.control` (one switcher step on the batched assigner's superset OCP),
:mod:`~.loop` (the control step, the scan and the vmap), :mod:`~.logs` (the records read
back as host episode logs, for the host metrics). Design and measurements:
``docs/design/closed_loop.md``.
"""

from mpcbuilder.driving.closed_loop.control import Controller, controller
from mpcbuilder.driving.closed_loop.logs import episode_logs
from mpcbuilder.driving.closed_loop.loop import (
    GraphPlanner,
    LoopSettings,
    StepRecord,
    loop_settings,
    run_episodes,
)
from mpcbuilder.driving.closed_loop.tasks import BuilderTasks, TaskCode

__all__ = [
    "BuilderTasks",
    "Controller",
    "GraphPlanner",
    "LoopSettings",
    "StepRecord",
    "TaskCode",
    "controller",
    "episode_logs",
    "loop_settings",
    "run_episodes",
]
