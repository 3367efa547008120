"""The optimal control problem: a composed primitive plus horizon, Δτ and input bounds.

``OCP(model, horizon=N, dt=Δτ, u_min, u_max)`` is eq. (1)-(5) of the paper. It rolls the
composite dynamics out with forward Euler, ``x_{k+1} = x_k + f(x_k, u_k) Δτ``, and evaluates
``J_k``, ``g_k``, ``h_k`` at every stage ``k = 0..N``:

* stages ``k < N`` see ``(x_k, u_k, u_{k-1})``; ``u_{-1}`` is the input applied last;
* the terminal stage ``k = N`` sees ``x_N`` with the last input held (zero-order hold), so
  its rate terms vanish.

The MPPI stage cost ``C_k = J_k + μ (1[g_k > 0] + 1[h_k ≠ 0])`` is
:meth:`OCP.mppi_stage_cost`, parameterised by a :class:`Penalty`; :meth:`OCP.mppi_cost`
sums it over one input sequence and :meth:`OCP.mppi_costs` over K of them at once.

This module holds the :class:`OCP` value itself; the pieces it is made of live beside
it, one concept each: :mod:`mpcbuilder.penalty` (:class:`Penalty`),
:mod:`mpcbuilder.trajectory` (:class:`Trajectory`, :func:`shift`),
:mod:`mpcbuilder.rollout` (the Euler scan), :mod:`mpcbuilder.sample_costs` (the K-sample
costs) and :mod:`mpcbuilder.ocp_checks` (the host-side checks). ``Penalty``,
``Trajectory`` and ``shift`` are importable from here as before.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import jax.numpy as jnp

from mpcbuilder import rollout as _rollout
from mpcbuilder import sample_costs as _sample_costs
from mpcbuilder._pytree import DTYPE, as_float, convert_fields, pytree_dataclass, static
from mpcbuilder.ocp_checks import check_input_use, check_numbers, checked_x0
from mpcbuilder.penalty import Penalty
from mpcbuilder.primitive import U_MAX, U_MIN, Array, CompositionError, Primitive, Stage, compose
from mpcbuilder.trajectory import Trajectory, shift

__all__ = ["OCP", "Penalty", "Trajectory", "shift", "U_MIN", "U_MAX"]  # U_*: compatibility


@pytree_dataclass
class OCP:
    """An optimal control problem ``O = (U, P_1 ⊕ ... ⊕ P_M)`` with horizon and Δτ.

    Attributes:
      model: the composed primitive (any :class:`Primitive`; a tuple/list is composed).
      u_min, u_max: input bounds U, one value per input (a scalar is used for every
        input). Default: the box the model's parts declare (``Primitive.input_bounds``;
        the ``KinematicBicycle`` declares highway-env's ``(-5, -π/4)``, ``(5, π/4)``).
        There is no library-wide default: a model that declares no bounds needs them.
      dt: Δτ [s], default 0.05 (a traced number), must be positive.
      horizon: N, default 20 (static: it fixes the shapes).

    Raises:
      CompositionError: at construction, if the model reads a state that no part owns,
        a part reads ``u`` without declaring ``input_names``, or the input bounds do not
        match the model's input space.
      ValueError: no bounds are given or declared, ``u_min > u_max`` for some input,
        ``dt <= 0`` or non-finite, or ``horizon < 1``.
      TypeError: a number is not a number (a string, say).

    Example:
      >>> from mpcbuilder.primitives import KinematicBicycle, LaneKeep, ConstantSpeed
      >>> ocp = OCP(KinematicBicycle() + LaneKeep() + ConstantSpeed())
      >>> traj = ocp.rollout({"x": 0.0, "y": 0.0, "theta": 0.0, "v": 25.0},
      ...                    jnp.zeros((20, 2)))
      >>> traj.g.shape
      (21, 6)
    """

    model: Primitive
    u_min: Array = None  # type: ignore[assignment]  # the model's declared bounds
    u_max: Array = None  # type: ignore[assignment]
    dt: Array = 0.05
    horizon: int = static(20)

    def __post_init__(self) -> None:
        if isinstance(self.model, (tuple, list)):
            object.__setattr__(self, "model", compose(*self.model))
        if not isinstance(self.model, Primitive):
            convert_fields(self, ("u_min", "u_max", "dt"))
            return  # unflatten placeholder
        model = self.model
        names = model.input_names
        missing = model.required_states()
        if missing:
            raise CompositionError(
                f"states {sorted(missing)} are read but owned by no primitive of "
                f"{model.name!r}; compose a primitive that owns them (e.g. KinematicBicycle)"
            )
        if self.u_min is None or self.u_max is None:
            box = model.input_bounds
            if box is None:
                raise ValueError(
                    f"OCP of {model.name!r}: u_min and u_max are required, since no part "
                    "declares input_bounds (see Primitive's docstring)"
                )
            if self.u_min is None:
                object.__setattr__(self, "u_min", box[0])
            if self.u_max is None:
                object.__setattr__(self, "u_max", box[1])
        convert_fields(self, ("u_min", "u_max", "dt"))
        if not isinstance(self.horizon, int) or isinstance(self.horizon, bool) or self.horizon < 1:
            raise ValueError(
                f"OCP of {model.name!r}: horizon must be a positive int, got {self.horizon!r}"
            )
        check_numbers(self, names)
        check_input_use(self)

    # ----- structure -------------------------------------------------------------------
    @property
    def n_u(self) -> int:
        return int(jnp.shape(self.u_min)[0])

    @property
    def input_names(self) -> tuple[str, ...]:
        """The model's declared input names, or ``u[0], u[1], ...`` if it declares none."""
        names = self.model.input_names
        return tuple(names) if names is not None else tuple(f"u[{i}]" for i in range(self.n_u))

    def check_x0(self, x0: Mapping[str, Any], owner: str = "OCP", finite: bool = True) -> dict:
        """``x0`` converted to float32 host arrays, checked on the host (microseconds).

        For the public entry points (solvers, feasibility) before any compiled code runs,
        so that a bad measurement is named instead of surfacing as a broadcasting error
        inside ``jit`` or, worse, as a finite random-looking input. Tracers pass unchecked
        (a caller inside ``jit`` checks its own inputs).

        Args:
          x0: the measured state, ``{name: value}`` (extra names are allowed: one physical
            state serves every OCP).
          owner: how the error messages name the caller (``"MPPI.step"``).
          finite: refuse NaN and inf values.

        Raises:
          TypeError: ``x0`` is not a mapping, or a value is not a number.
          ValueError: a value has a shape the state does not have, or is non-finite.
        """
        return checked_x0(self, x0, owner, finite)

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

    def clip(self, us: Array, axis: int = -1) -> Array:
        """Clip inputs to U; ``axis`` is the input axis of ``us``."""
        shape = [1] * jnp.ndim(us)
        shape[axis] = -1
        return jnp.clip(us, jnp.reshape(self.u_min, shape), jnp.reshape(self.u_max, shape))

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
        return _rollout.scan_stages(self, x0, us, u_prev, lambda ocp, extra: per_stage)

    def rollout(self, x0: Mapping[str, Any], us: Array, u_prev: Array | None = None) -> Trajectory:
        """Rollout from ``x(t)`` (eq. 5) with states, stage costs and constraint residuals."""

        def per_stage_of(ocp: OCP, _):
            m = ocp.model
            return lambda s: (s.x, m.cost(s), m.inequality(s), m.equality(s))

        states, cost, g, h = _rollout.scan_stages(self, x0, us, u_prev, per_stage_of)
        return Trajectory(states, cost, g, h)

    def total_cost(self, x0: Mapping[str, Any], us: Array, u_prev: Array | None = None) -> Array:
        """``J_{0:N}`` of an input sequence."""
        return jnp.sum(_rollout.scan_stages(self, x0, us, u_prev, lambda ocp, _: ocp.model.cost))

    def mppi_stage_cost(self, s: Stage, penalty: Penalty | None = None) -> Array:
        """``C_k = J_k + penalty(g_k, h_k)`` (paper eq. 14)."""
        penalty = Penalty() if penalty is None else penalty
        return self.model.cost(s) + penalty.of(self.model, s)

    def mppi_cost(
        self,
        x0: Mapping[str, Any],
        us: Array,
        u_prev: Array | None = None,
        penalty: Penalty | None = None,
    ) -> Array:
        """``Σ_k C_k`` of one input sequence ``(N, n_u)``."""
        penalty = Penalty() if penalty is None else penalty
        costs = _rollout.scan_stages(
            self, x0, us, u_prev, lambda ocp, pen: lambda s: ocp.mppi_stage_cost(s, pen), penalty
        )
        return jnp.sum(costs)

    def mppi_costs(
        self,
        x0: Mapping[str, Any],
        samples: Array,
        u_prev: Array | None = None,
        penalty: Penalty | None = None,
    ) -> Array:
        """``Σ_k C_k`` of K input sequences at once, ``samples`` shaped ``(N, n_u, K)``
        (or given as ``n_u`` arrays ``(N, K)``, one per input, as MPPI draws them).

        Equal to ``vmap(mppi_cost)`` over the last axis, organised for speed: the scan
        over the horizon is outside, the map over samples inside, with the sample axis
        last, so every state component is one contiguous ``(K,)`` row per step and the
        stage costs accumulate in the carry (measured in ``benchmarks``: about 3x faster
        on XLA:CPU than mapping a per-sample scan over ``(K, N, n_u)`` samples).
        """
        penalty = Penalty() if penalty is None else penalty
        return _sample_costs.mppi_costs(self, x0, samples, u_prev, penalty)

    def input_driven_states(self, x0: Mapping[str, Array], u: Array) -> frozenset[str]:
        """Names of the states whose trajectory depends on the inputs (structure only).

        A forward dependency pass over the dynamics' jaxpr, iterated to a fixed point
        (a state driven by an input-driven state is input-driven too). Conservative: an
        equation with any dependent input makes all its outputs dependent.
        """
        return _sample_costs.input_driven_states(self, x0, u)

    def replace(self, **changes: Any) -> OCP:
        """A copy with some fields changed (numbers or structure)."""
        import dataclasses

        return dataclasses.replace(self, **changes)
