"""Solvers for composed OCPs: sampling-based MPPI and gradient-based shooting on optax."""

from mpcbuilder.solvers.mppi import MPPI, MPPIParams, MPPIResult, MPPIState, mppi_step

__all__ = ["MPPI", "MPPIParams", "MPPIResult", "MPPIState", "mppi_step"]
