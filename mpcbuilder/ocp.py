"""The optimal control problem: a composed primitive plus horizon, Δτ and input bounds.

``OCP(model, horizon=N, dt=Δτ, u_min, u_max)`` is eq. (1)-(5) of the paper. It rolls the
composite dynamics out with forward Euler, ``x_{k+1} = x_k + f(x_k, u_k) Δτ``, and evaluates
``J_k``, ``g_k``, ``h_k`` at every stage ``k = 0..N``:

* stages ``k < N`` see ``(x_k, u_k, u_{k-1})``; ``u_{-1}`` is the input applied last;
* the terminal stage ``k = N`` sees ``x_N`` with the last input held (zero-order hold), so
  its rate terms vanish.

The MPPI stage cost ``C_k = J_k + μ (1[g_k > 0] + 1[h_k ≠ 0])`` is :meth:`OCP.mppi_cost`,
parameterised by a :class:`Penalty`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp

from mpcbuilder._pytree import (
    DTYPE,
    as_float,
    check_shape,
    convert_fields,
    pytree_dataclass,
    static,
)
from mpcbuilder.compose import CompositionError, compose
from mpcbuilder.primitive import Array, Primitive, Stage

#: Default input bounds U for u = (a, delta): highway-env's ±5 m/s² and ±π/4 rad.
U_MIN = (-5.0, -math.pi / 4)
U_MAX = (5.0, math.pi / 4)


@pytree_dataclass
class Penalty:
    """How MPPI turns constraints into cost (paper eq. 14), plus an opt-in shaping term.

    ``C_k = J_k + μ (n_g,k + n_h,k) + quadratic * (Σ max(0, g)^2 + Σ h^2)`` where, with
    ``count="each"`` (default), ``n_g,k`` is the *number* of violated entries of the
    vector ``g_k`` (and ``n_h,k`` of entries with ``|h| > h_tol``); with ``count="any"``
    each vector counts once, i.e. the indicator of "some entry is violated". Counting
    each entry keeps a gradient of sorts when several constraints are violated at once.

    Attributes:
      mu: indicator weight μ, default 100 (the paper's value).
      quadratic: weight of the smooth shaping term, default 0 (the paper's form). The
        highway loop uses a small positive value: with indicators only, every sample pays
        the same μ once a violation is unavoidable and MPPI has no direction.
      h_tol: tolerance of the equality indicator, default 1e-3.
      count: ``"each"`` or ``"any"`` (static).
    """

    mu: Array = 100.0
    quadratic: Array = 0.0
    h_tol: Array = 1e-3
    count: Literal["each", "any"] = static("each")

    def __post_init__(self) -> None:
        if self.count not in ("each", "any"):
            raise ValueError(f"count must be 'each' or 'any', got {self.count!r}")
        convert_fields(self, ("mu", "quadratic", "h_tol"))

    def __call__(self, g: Array, h: Array) -> Array:
        g_viol = (g > 0).astype(DTYPE)
        h_viol = (jnp.abs(h) > self.h_tol).astype(DTYPE)
        if self.count == "any":
            n = jnp.max(g_viol, initial=0.0) + jnp.max(h_viol, initial=0.0)
        else:
            n = jnp.sum(g_viol) + jnp.sum(h_viol)
        smooth = jnp.sum(jnp.maximum(g, 0.0) ** 2) + jnp.sum(h * h)
        return self.mu * n + self.quadratic * smooth


class Trajectory(NamedTuple):
    """A rollout: states and per-stage values for ``k = 0..N`` (leading axis ``N + 1``)."""

    states: dict[str, Array]
    cost: Array  # (N + 1,) stage costs J_k
    g: Array  # (N + 1, n_g)
    h: Array  # (N + 1, n_h)

    @property
    def total_cost(self) -> Array:
        """``J_{0:N} = Σ_k J_k`` (eq. 3)."""
        return jnp.sum(self.cost)


@pytree_dataclass
class OCP:
    """An optimal control problem ``O = (U, P_1 ⊕ ... ⊕ P_M)`` with horizon and Δτ.

    Attributes:
      model: the composed primitive (any :class:`Primitive`; a tuple/list is composed).
      u_min, u_max: input bounds U, default highway-env's ``(-5, -π/4)`` and ``(5, π/4)``.
      dt: Δτ [s], default 0.05 (a traced number).
      horizon: N, default 20 (static: it fixes the shapes).

    Raises:
      CompositionError: at construction, if the model reads a state that no part owns,
        or the input bounds do not match the model's input space.

    Example:
      >>> from mpcbuilder.primitives import KinematicBicycle, LaneKeep, ConstantSpeed
      >>> ocp = OCP(KinematicBicycle() + LaneKeep() + ConstantSpeed())
      >>> traj = ocp.rollout({"x": 0.0, "y": 0.0, "theta": 0.0, "v": 25.0},
      ...                    jnp.zeros((20, 2)))
      >>> traj.g.shape
      (21, 6)
    """

    model: Primitive
    u_min: Array = U_MIN
    u_max: Array = U_MAX
    dt: Array = 0.05
    horizon: int = static(20)

    def __post_init__(self) -> None:
        if isinstance(self.model, (tuple, list)):
            object.__setattr__(self, "model", compose(*self.model))
        convert_fields(self, ("u_min", "u_max", "dt"))
        if not isinstance(self.model, Primitive):
            return  # unflatten placeholder
        if not isinstance(self.horizon, int) or self.horizon < 1:
            raise ValueError(f"horizon must be a positive int, got {self.horizon!r}")
        missing = self.model.required_states()
        if missing:
            raise CompositionError(
                f"states {sorted(missing)} are read but owned by no primitive of "
                f"{self.model.name!r}; compose a primitive that owns them (e.g. KinematicBicycle)"
            )
        names = self.model.input_names
        n_u = len(names) if names is not None else None
        if n_u is not None:
            check_shape("OCP", "u_min", self.u_min, (n_u,))
            check_shape("OCP", "u_max", self.u_max, (n_u,))

    # ----- structure -------------------------------------------------------------------
    @property
    def n_u(self) -> int:
        return int(jnp.shape(self.u_min)[0])

    def state_spec(self) -> dict[str, tuple[int, ...]]:
        return self.model.state_spec()

    def inequality_names(self) -> tuple[str, ...]:
        return self.model.inequality_names()

    def equality_names(self) -> tuple[str, ...]:
        return self.model.equality_names()

    # ----- numbers ---------------------------------------------------------------------
    def initial_state(self, x0: Mapping[str, Any]) -> dict[str, Array]:
        """The OCP's ``x(t)`` from a measured state.

        States the primitives carry themselves (e.g. surrounding vehicles) come from the
        model; the rest must be in ``x0``. Entries of ``x0`` the OCP does not own are
        ignored, so one physical state dict serves every OCP (and the iOCP duplicates it).
        """
        spec = self.state_spec()
        if all(name in x0 for name in spec):
            values = x0  # already a full state of this OCP (e.g. resolved once by a solver)
        else:
            values = self.model.initial_state_from(x0)
        out = {}
        for name, shape in spec.items():
            out[name] = jnp.broadcast_to(jnp.asarray(as_float(values[name]), DTYPE), shape)
        return out

    def clip(self, us: Array) -> Array:
        """Clip an input sequence to U."""
        return jnp.clip(us, self.u_min, self.u_max)

    def scan(
        self,
        x0: Mapping[str, Any],
        us: Array,
        u_prev: Array | None,
        per_stage: Callable[[Stage], Any],
    ) -> Any:
        """Roll out ``us`` (shape ``(N, n_u)``) and map ``per_stage`` over stages 0..N.

        Returns ``per_stage``'s outputs stacked on a leading axis of length ``N + 1``.
        This is the one rollout every other method (and every solver) uses.
        """
        x0 = self.initial_state(x0)
        us = jnp.asarray(us, DTYPE)
        check_shape("rollout", "us", us, (self.horizon, self.n_u))
        u_prev = jnp.zeros_like(us[0]) if u_prev is None else jnp.asarray(u_prev, DTYPE)
        model, dt = self.model, self.dt

        def body(carry, inputs):
            x, up = carry
            u, k = inputs
            dx = model.dynamics(x, u)
            out = per_stage(Stage(x, u, up, dx, k * dt, dt))
            x_next = {n: x[n] + dx[n] * dt if n in dx else x[n] for n in x}
            return (x_next, u), out

        ks = jnp.arange(self.horizon, dtype=DTYPE)
        (x_n, u_last), outs = jax.lax.scan(body, (x0, u_prev), (us, ks))
        dx_n = model.dynamics(x_n, u_last)
        terminal = per_stage(Stage(x_n, u_last, u_last, dx_n, self.horizon * dt, dt))
        return jax.tree.map(lambda a, b: jnp.concatenate([a, b[None]]), outs, terminal)

    def rollout(self, x0: Mapping[str, Any], us: Array, u_prev: Array | None = None) -> Trajectory:
        """Rollout from ``x(t)`` (eq. 5) with states, stage costs and constraint residuals."""
        model = self.model

        def per_stage(s: Stage):
            return s.x, model.cost(s), model.inequality(s), model.equality(s)

        states, cost, g, h = self.scan(x0, us, u_prev, per_stage)
        return Trajectory(states, cost, g, h)

    def total_cost(self, x0: Mapping[str, Any], us: Array, u_prev: Array | None = None) -> Array:
        """``J_{0:N}`` of an input sequence."""
        return jnp.sum(self.scan(x0, us, u_prev, self.model.cost))

    def mppi_cost(
        self,
        x0: Mapping[str, Any],
        us: Array,
        u_prev: Array | None = None,
        penalty: Penalty | None = None,
    ) -> Array:
        """``Σ_k C_k`` with ``C_k = J_k + penalty(g_k, h_k)`` (paper eq. 14)."""
        penalty = Penalty() if penalty is None else penalty
        model = self.model

        def per_stage(s: Stage):
            return model.cost(s) + penalty(model.inequality(s), model.equality(s))

        return jnp.sum(self.scan(x0, us, u_prev, per_stage))

    def replace(self, **changes: Any) -> OCP:
        """A copy with some fields changed (numbers or structure)."""
        import dataclasses

        return dataclasses.replace(self, **changes)


def shift(us: Array) -> Array:
    """Warm start: drop the first input and repeat the last, ``û(k+1 | t-1)``."""
    return jnp.concatenate([us[1:], us[-1:]], axis=0)
