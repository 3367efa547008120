"""mpcbuilder: MPC primitives that form an algebra, in JAX.

Compose primitives with ``+`` (the paper's ⊕, :func:`compose`), wrap them in an
:class:`OCP`, join two OCPs with :func:`iocp`, check feasibility with
:func:`check_feasibility`, solve with :class:`MPPI` (or :class:`Shooting`), switch
between two OCPs safely with :class:`Switcher` (Algorithm 2), and solve B problems of
one structure at once with :class:`BatchSolver` (:func:`stack` them first).
"""

from mpcbuilder._pytree import convert_fields, pytree_dataclass, static
from mpcbuilder.commands import Command
from mpcbuilder.compose import Composite, CompositionError, compose
from mpcbuilder.feasibility import Feasibility, check_feasibility
from mpcbuilder.iocp import Intermediate, iocp
from mpcbuilder.jit_cache import StructureCache, enable_persistent_cache
from mpcbuilder.ocp import OCP, Penalty, Trajectory, shift
from mpcbuilder.primitive import Empty, MissingStateError, Primitive, Stage
from mpcbuilder.report import Feedback, SwitchStatus, Violation
from mpcbuilder.runtime import use_cpus, use_small_loop_kernels
from mpcbuilder.scene import Observation
from mpcbuilder.solvers.batch import BatchSolver, stack
from mpcbuilder.solvers.mppi import MPPI, MPPIParams, MPPIResult, MPPIState
from mpcbuilder.solvers.shooting import Shooting, ShootingParams, ShootingResult, ShootingState
from mpcbuilder.switcher import Mode, Switcher, SwitcherState, SwitchResult

__all__ = [
    "MPPI",
    "OCP",
    "BatchSolver",
    "MissingStateError",
    "Mode",
    "SwitchResult",
    "Switcher",
    "SwitcherState",
    "Command",
    "Composite",
    "CompositionError",
    "Empty",
    "Feasibility",
    "Feedback",
    "Intermediate",
    "MPPIParams",
    "MPPIResult",
    "MPPIState",
    "Observation",
    "Penalty",
    "Primitive",
    "Shooting",
    "ShootingParams",
    "ShootingResult",
    "ShootingState",
    "Stage",
    "StructureCache",
    "SwitchStatus",
    "Trajectory",
    "Violation",
    "check_feasibility",
    "convert_fields",
    "enable_persistent_cache",
    "compose",
    "iocp",
    "pytree_dataclass",
    "shift",
    "stack",
    "static",
    "use_cpus",
    "use_small_loop_kernels",
]
