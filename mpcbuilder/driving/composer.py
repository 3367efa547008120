"""The MPC Composer (paper Section IV-D): an OCP from an assignment, with ⊕ only."""

from __future__ import annotations

import dataclasses

from mpcbuilder.driving.assigner import Assignment
from mpcbuilder.ocp import OCP
from mpcbuilder.primitive import Primitive, compose
from mpcbuilder.primitives import KinematicBicycle


@dataclasses.dataclass(frozen=True)
class Composer:
    """Builds ``O = (U, KBM ⊕ lateral ⊕ longitudinal ⊕ safety...)``.

    Attributes:
      ego: the ego-dynamics primitive, default highway-env's bicycle.
      horizon: N, default 20.
      dt: Δτ [s], default 0.05.
      u_min, u_max: input bounds U; default None: the box the ego model declares
        (``KinematicBicycle``: highway-env's ``±5 m/s²``, ``±π/4 rad``).
    """

    ego: Primitive = dataclasses.field(default_factory=KinematicBicycle)
    horizon: int = 20
    dt: float = 0.05
    u_min: tuple[float, ...] | None = None
    u_max: tuple[float, ...] | None = None

    def __call__(self, assignment: Assignment) -> OCP:
        return self.of(*assignment.primitives())

    def of(self, *primitives: Primitive) -> OCP:
        """``(U, ego ⊕ primitives...)`` with this composer's bounds, ``dt`` and horizon."""
        model = compose(self.ego, *primitives)
        return OCP(model, u_min=self.u_min, u_max=self.u_max, dt=self.dt, horizon=self.horizon)
