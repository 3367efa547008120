"""Solvers for composed OCPs: sampling-based MPPI and gradient-based shooting on optax."""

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
    "MPPIParams",
    "MPPIResult",
    "MPPIState",
    "Shooting",
    "ShootingParams",
    "ShootingResult",
    "ShootingState",
    "mppi_step",
    "shooting_loss",
    "shooting_step",
]
