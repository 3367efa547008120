"""Solvers for composed OCPs: sampling-based MPPI and gradient-based shooting on optax."""

from mpcbuilder.solvers.batch import BatchSolver, Stacked, StructureMismatch, stack, stack_leaves
from mpcbuilder.solvers.mppi import MPPI, MPPIParams, MPPIResult, MPPIState, mppi_step
from mpcbuilder.solvers.shooting import (
    Shooting,
    ShootingParams,
    ShootingResult,
    ShootingState,
    shooting_loss,
    shooting_step,
)

__all__ = [
    "MPPI",
    "BatchSolver",
    "Stacked",
    "StructureMismatch",
    "MPPIParams",
    "MPPIResult",
    "MPPIState",
    "Shooting",
    "ShootingParams",
    "ShootingResult",
    "ShootingState",
    "mppi_step",
    "stack",
    "stack_leaves",
    "shooting_loss",
    "shooting_step",
]
