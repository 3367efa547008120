"""mpcbuilder: MPC primitives that form an algebra, in JAX.

Compose primitives with ``+`` (the paper's ⊕, :func:`compose`), wrap them in an
:class:`OCP`, join two OCPs with :func:`iocp`, check feasibility with
:func:`check_feasibility`, solve with :class:`MPPI` (or :class:`Shooting`), switch
between two OCPs safely with :class:`Switcher` (Algorithm 2), and solve B problems of
one structure at once with :class:`BatchSolver` (:func:`stack` them first).

The root holds what a user composes and solves with. Elsewhere, reached for on purpose:
:mod:`mpcbuilder.primitives` (Table I's primitives), :mod:`mpcbuilder.driving` (the
paper's application: commands, the assigner, :class:`~mpcbuilder.driving.MPCBuilder`, the
highway-env loop), :mod:`mpcbuilder.solvers` (solver states and results),
:mod:`mpcbuilder.runtime` (process-level knobs: CPU devices, XLA flags, compile caches)
and :mod:`mpcbuilder.testing` (checks for your own primitives).
"""

from mpcbuilder._pytree import convert_fields, pytree_dataclass, static
from mpcbuilder.feasibility import Feasibility, check_feasibility
from mpcbuilder.iocp import Intermediate, iocp
from mpcbuilder.ocp import OCP, Penalty, Trajectory, shift
from mpcbuilder.one_of import OneOf
from mpcbuilder.primitive import (
    Composite,
    CompositionError,
    Empty,
    MissingStateError,
    Primitive,
    Stage,
    compose,
)
from mpcbuilder.report import Violation
from mpcbuilder.solvers.batch import BatchSolver, stack
from mpcbuilder.solvers.mppi import MPPI, MPPIParams
from mpcbuilder.solvers.shooting import Shooting, ShootingParams
from mpcbuilder.switcher import Mode, Switcher

__all__ = [
    "MPPI",
    "OCP",
    "OneOf",
    "BatchSolver",
    "Composite",
    "CompositionError",
    "Empty",
    "Feasibility",
    "Intermediate",
    "MPPIParams",
    "MissingStateError",
    "Mode",
    "Penalty",
    "Primitive",
    "Shooting",
    "ShootingParams",
    "Stage",
    "Switcher",
    "Trajectory",
    "Violation",
    "check_feasibility",
    "compose",
    "convert_fields",
    "iocp",
    "pytree_dataclass",
    "shift",
    "stack",
    "static",
]
