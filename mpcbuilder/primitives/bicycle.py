"""Ego dynamics: the kinematic bicycle model (Table I, KBM)."""

from __future__ import annotations

import jax

from mpcbuilder._pytree import convert_fields, pytree_dataclass, static
from mpcbuilder.primitive import DELTA, INPUTS, U_MAX, U_MIN, Array, Primitive, Shape, State
from mpcbuilder.trig import METHODS, Method, sin_cos

#: Vehicle length of highway-env's ``Vehicle`` [m]; its axles sit at +-LENGTH/2.
HIGHWAY_ENV_LENGTH = 5.0


@pytree_dataclass
class KinematicBicycle(Primitive):
    """Slip-angle kinematic bicycle, ``X_ego = (x, y, theta, v)``, ``u = (a, delta)``.

    .. math::
        \\beta = \\arctan(\\tfrac{l_r}{l_f + l_r} \\tan\\delta),\\quad
        \\dot x = v\\cos(\\theta+\\beta),\\ \\dot y = v\\sin(\\theta+\\beta),\\
        \\dot\\theta = v\\sin\\beta / l_r,\\ \\dot v = a.

    With the defaults ``l_f = l_r = 2.5`` m this is exactly highway-env's ``Vehicle``
    (length 5 m, ``beta = arctan(tan(delta) / 2)``), so one Euler step with
    ``dt = 0.05`` equals one simulator step at 20 Hz. ``delta`` is the front-wheel angle.

    Inputs ``("a", "delta")`` within highway-env's box ``±5 m/s²``, ``±π/4 rad``
    (``input_bounds``: an OCP of this model needs no explicit bounds).

    No cost and no constraints (Table I). The model avoids ``tan`` and ``arctan``:
    ``cos(beta) = 1 / sqrt(1 + t^2)``, ``sin(beta) = t cos(beta)`` with
    ``t = l_r / (l_f + l_r) * sin(delta) / cos(delta)``, which is algebraically identical
    and cheaper on XLA:CPU.

    Attributes:
      l_f: distance from the centre of mass to the front axle [m], default 2.5.
      l_r: distance from the centre of mass to the rear axle [m], default 2.5.
      trig: how ``sin``/``cos`` of ``delta`` and ``theta`` are computed (static):
        ``"xla"`` (default) with ``jnp.sin``/``jnp.cos``, or the opt-in
        ``"polynomial"`` with :func:`mpcbuilder.trig.sincos`, much faster on XLA:CPU
        (the MPPI step on the paper's OCP 21-30 % faster for K = 1024-16384 on one
        core, ``python -m benchmarks --cpus 0 --cases paper,trig``) and accurate to
        1e-7 absolute instead of about 3e-8; see :mod:`mpcbuilder.trig`.
      name: label used in reports, default ``"ego"``.
    """

    l_f: Array = 2.5
    l_r: Array = 2.5
    trig: Method = static("xla")
    name: str = static("ego")

    input_names = INPUTS
    #: highway-env's actuator limits, the OCP's U unless it is given explicitly.
    input_bounds = (U_MIN, U_MAX)

    def __post_init__(self) -> None:
        if self.trig not in METHODS:
            raise ValueError(f"trig must be one of {METHODS}, got {self.trig!r}")
        convert_fields(self, floats=("l_f", "l_r"))

    def state_spec(self) -> dict[str, Shape]:
        return {"x": (), "y": (), "theta": (), "v": ()}

    def dynamics(self, x: State, u: Array) -> dict[str, Array]:
        sin_d, cos_d = sin_cos(u[DELTA], self.trig)
        t = (self.l_r / (self.l_f + self.l_r)) * sin_d / cos_d
        cos_b = jax.lax.rsqrt(1.0 + t * t)
        sin_b = t * cos_b
        s, c = sin_cos(x["theta"], self.trig)
        v = x["v"]
        return {
            "x": v * (c * cos_b - s * sin_b),
            "y": v * (s * cos_b + c * sin_b),
            "theta": v * sin_b / self.l_r,
            "v": u[0],
        }
