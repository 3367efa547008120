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
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from mpcbuilder._pytree import (
    DTYPE,
    as_float,
    check_shape,
    convert_fields,
    is_concrete,
    is_known_zero,
    one_vector,
    pytree_dataclass,
    static,
)
from mpcbuilder.primitive import U_MAX, U_MIN, Array, CompositionError, Primitive, Stage, compose

__all__ = ["OCP", "Penalty", "Trajectory", "shift", "U_MIN", "U_MAX"]  # U_*: compatibility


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
        the same μ once a violation is unavoidable and MPPI has no direction. Whether the
        term exists is structure (decided at construction from ``quadratic != 0``); its
        weight is a traced number, so 1.0 → 2.0 does not recompile, 0 → 1.0 does.
      h_tol: tolerance of the equality indicator, default 1e-3.
      count: ``"each"`` or ``"any"`` (static).
    """

    mu: Array = 100.0
    quadratic: Array = 0.0
    h_tol: Array = 1e-3
    count: Literal["each", "any"] = static("each")
    shaped: bool | None = static(None)

    def __post_init__(self) -> None:
        if self.count not in ("each", "any"):
            raise ValueError(f"count must be 'each' or 'any', got {self.count!r}")
        if self.shaped is None:
            object.__setattr__(self, "shaped", not is_known_zero(self.quadratic))
        convert_fields(self, ("mu", "quadratic", "h_tol"))

    def __call__(self, g: Array, h: Array) -> Array:
        """The penalty of one constraint group (vectors ``g`` and ``h``)."""
        g_viol = (g > 0).astype(DTYPE)
        h_viol = (jnp.abs(h) > self.h_tol).astype(DTYPE)
        if self.count == "any":
            n = jnp.max(g_viol, initial=0.0) + jnp.max(h_viol, initial=0.0)
        else:
            n = jnp.sum(g_viol) + jnp.sum(h_viol)
        out = self.mu * n
        if self.shaped:
            out = out + self.quadratic * (jnp.sum(jnp.maximum(g, 0.0) ** 2) + jnp.sum(h * h))
        return out

    def of(self, model: Primitive, s: Stage) -> Array:
        """The penalty of ``model`` at stage ``s``, summed over its constraint groups."""
        if self.count == "any":  # one indicator over the whole vector
            return self(model.inequality(s), model.equality(s))
        total = jnp.zeros((), DTYPE)
        for g, h in model.constraint_groups(s):
            if g.size or h.size:
                total = total + self(g, h)
        return total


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
        self._check_numbers(names)
        _check_input_use(self)

    def _check_numbers(self, names: tuple[str, ...] | None) -> None:
        """Host-side checks of the concrete numbers (tracers pass: the OCP may be built
        inside ``jit``)."""
        who = f"OCP of {self.model.name!r}"
        if is_concrete(self.dt):
            dt = np.asarray(self.dt)
            if dt.shape != () or not np.isfinite(dt) or dt <= 0:
                raise ValueError(f"{who}: dt must be a positive finite scalar, got {dt.tolist()}")
        n_u = len(names) if names is not None else None
        for field in ("u_min", "u_max"):
            value = getattr(self, field)
            if not is_concrete(value):
                continue
            if n_u is None:  # no declared input space: the bounds give its size
                if np.ndim(value) != 1:
                    raise ValueError(
                        f"{who}: {field} must be a vector, one value per input, "
                        f"got shape {np.shape(value)} (no part declares input_names)"
                    )
                n_u = int(np.shape(value)[0])
            elif np.ndim(value) == 0:  # a scalar bound for every input
                object.__setattr__(self, field, np.full((n_u,), value, np.float32))
            got = tuple(np.shape(getattr(self, field)))
            if got != (n_u,):
                raise ValueError(
                    f"OCP.{field} must have shape {(n_u,)}, one value per input "
                    f"{self.input_names if names is not None else ''} of "
                    f"{self.model.name!r}, got {got}"
                )
        lo, hi = self.u_min, self.u_max
        if is_concrete(lo) and is_concrete(hi) and np.shape(lo) == np.shape(hi):
            bad = np.flatnonzero(np.asarray(lo) > np.asarray(hi))
            if bad.size:
                i = int(bad[0])
                label = names[i] if names is not None else f"u[{i}]"
                raise ValueError(
                    f"{who}: u_min > u_max for input {label!r} "
                    f"({float(np.asarray(lo)[i])} > {float(np.asarray(hi)[i])})"
                )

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
        if not isinstance(x0, Mapping):
            raise TypeError(f"{owner}: x0 must be a mapping {{state name: value}}, got {x0!r}")
        shapes = _state_shapes(self)
        out = {}
        for name, value in x0.items():
            try:
                a = as_float(value)
            except (TypeError, ValueError) as e:
                raise TypeError(
                    f"{owner}: x0[{name!r}] must be a number, got {value!r} "
                    f"({type(value).__name__})"
                ) from e
            if not isinstance(a, (np.ndarray, jax.Array)):
                raise TypeError(
                    f"{owner}: x0[{name!r}] must be a number, got {value!r} "
                    f"({type(value).__name__})"
                )
            if is_concrete(a):
                shape = shapes.get(name)
                if shape is not None:
                    try:
                        ok = np.broadcast_shapes(np.shape(a), shape) == shape
                    except ValueError:
                        ok = False
                    if not ok:
                        owner_p = _owner_of(self.model, name)
                        raise ValueError(
                            f"{owner}: x0[{name!r}] has shape {tuple(np.shape(a))}, but state "
                            f"{name!r} of {owner_p!r} has shape {shape}"
                        )
                if finite and not np.isfinite(a).all():
                    raise ValueError(
                        f"{owner}: x0[{name!r}] is not finite ({np.asarray(a).tolist()}); "
                        "refusing to plan from a NaN or inf measurement"
                    )
            out[name] = a
        return out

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
        return self._scan(x0, us, u_prev, lambda ocp, extra: per_stage)

    def _scan(
        self,
        x0: Mapping[str, Any],
        us: Array,
        u_prev: Array | None,
        per_stage_of: Callable[[OCP, Any], Callable[[Stage], Any]],
        extra: Any = None,
    ) -> Any:
        """:meth:`scan` with ``per_stage`` built inside the loop from this OCP's numbers
        (and ``extra``'s, e.g. a :class:`Penalty`), passed in as one vector
        (:func:`mpcbuilder._pytree.one_vector`)."""
        x0 = self.initial_state(x0)
        us = jnp.asarray(us, DTYPE)
        check_shape("rollout", "us", us, (self.horizon, self.n_u))
        u_prev = jnp.zeros_like(us[0]) if u_prev is None else jnp.asarray(u_prev, DTYPE)

        # The carry and each stage's outputs travel as one flat vector: XLA:CPU then moves
        # one buffer per step instead of one per state and output (a copy and an update
        # kernel each, which dominate a single unbatched rollout).
        flat_x0, unravel_x = ravel_pytree(x0)
        numbers, unravel = one_vector((self, extra))

        def body(carry, inputs):
            flat_x, up = carry
            u, t = inputs
            ocp, ex = unravel(numbers)  # see _pytree.one_vector
            x_next, out = ocp._stage(unravel_x(flat_x), up, u, t, per_stage_of(ocp, ex))
            return (ravel_pytree(x_next)[0], u), ravel_pytree(out)[0]

        (flat_n, u_last), flat_outs = jax.lax.scan(body, (flat_x0, u_prev), (us, self._times()))
        terminal = self._terminal(unravel_x(flat_n), u_last, per_stage_of(self, extra))
        _, unravel_out = ravel_pytree(terminal)  # a stage's outputs: the terminal's structure
        outs = jax.vmap(unravel_out)(flat_outs)
        return jax.tree.map(lambda a, b: jnp.concatenate([a, b[None]]), outs, terminal)

    def _times(self) -> Array:
        return jnp.arange(self.horizon, dtype=DTYPE) * self.dt

    def _stage(self, x, up, u, t, per_stage):
        """One Euler step of one sample: ``(x_{k+1}, per_stage(stage_k))``."""
        dx = self.model.dynamics(x, u)
        out = per_stage(Stage(x, u, up, dx, t, self.dt))
        x_next = {n: x[n] + dx[n] * self.dt if n in dx else x[n] for n in x}
        return x_next, out

    def _terminal(self, x, u_last, per_stage):
        dx = self.model.dynamics(x, u_last)
        return per_stage(Stage(x, u_last, u_last, dx, self.horizon * self.dt, self.dt, True))

    def rollout(self, x0: Mapping[str, Any], us: Array, u_prev: Array | None = None) -> Trajectory:
        """Rollout from ``x(t)`` (eq. 5) with states, stage costs and constraint residuals."""

        def per_stage_of(ocp: OCP, _):
            m = ocp.model
            return lambda s: (s.x, m.cost(s), m.inequality(s), m.equality(s))

        states, cost, g, h = self._scan(x0, us, u_prev, per_stage_of)
        return Trajectory(states, cost, g, h)

    def total_cost(self, x0: Mapping[str, Any], us: Array, u_prev: Array | None = None) -> Array:
        """``J_{0:N}`` of an input sequence."""
        return jnp.sum(self._scan(x0, us, u_prev, lambda ocp, _: ocp.model.cost))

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
        costs = self._scan(
            x0, us, u_prev, lambda ocp, pen: lambda s: ocp.mppi_stage_cost(s, pen), penalty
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
        rows = self._input_rows(samples)
        k = rows[0].shape[-1]
        x0 = self.initial_state(x0)
        u_prev = jnp.zeros((self.n_u,), DTYPE) if u_prev is None else jnp.asarray(u_prev, DTYPE)
        # States the inputs never reach (surrounding vehicles at constant velocity) are the
        # same for every sample: keep them unbatched, one (n_slots,) row instead of K.
        moved = self.input_driven_states(x0, u_prev)
        axes = {n: -1 if n in moved else None for n in x0}
        x0 = {
            n: jnp.broadcast_to(v[..., None], (*v.shape, k)) if n in moved else v
            for n, v in x0.items()
        }
        numbers, unravel = one_vector((self, penalty))

        def body(carry, inputs):
            x, up, total = carry
            u, t = inputs
            ocp, pen = unravel(numbers)
            step = jax.vmap(
                lambda x, up, u, t: ocp._stage(
                    x, jnp.stack(up), jnp.stack(u), t, lambda s: ocp.mppi_stage_cost(s, pen)
                ),
                in_axes=(axes, -1, -1, None),
                out_axes=(axes, -1),
            )
            x_next, c = step(x, up, u, t)
            return (x_next, u, total + c), None

        stage_cost = lambda s: self.mppi_stage_cost(s, penalty)  # noqa: E731

        u_prev = tuple(jnp.broadcast_to(u_prev[i], (k,)) for i in range(self.n_u))
        carry = (x0, u_prev, jnp.zeros((k,), DTYPE))
        (x_n, u_last, total), _ = jax.lax.scan(body, carry, (rows, self._times()))
        u_last = jnp.stack(u_last)
        terminal = jax.vmap(
            lambda x, u: self._terminal(x, u, stage_cost), in_axes=(axes, -1), out_axes=-1
        )(x_n, u_last)
        return total + terminal

    def _input_rows(self, samples: Array | tuple[Array, ...]) -> tuple[Array, ...]:
        """``samples`` as one ``(N, K)`` array per input.

        Each input travels as its own row stack into the scan, stacked into ``u`` only
        inside the vmapped stage: a ``(2, K)`` slice of the samples read twice (``u[0]``,
        ``u[1]``) makes XLA outline the read, and LLVM then leaves the whole stage kernel
        unvectorised.
        """
        if isinstance(samples, (tuple, list)):
            rows = tuple(jnp.asarray(r, DTYPE) for r in samples)
            if len(rows) != self.n_u:
                raise ValueError(f"mppi_costs: {len(rows)} input rows for n_u = {self.n_u}")
            for i, r in enumerate(rows):
                check_shape("mppi_costs", f"samples[{i}]", r, (self.horizon, rows[0].shape[-1]))
            return rows
        samples = jnp.asarray(samples, DTYPE)
        check_shape("mppi_costs", "samples", samples, (self.horizon, self.n_u, samples.shape[-1]))
        return tuple(samples[:, i, :] for i in range(self.n_u))

    def input_driven_states(self, x0: Mapping[str, Array], u: Array) -> frozenset[str]:
        """Names of the states whose trajectory depends on the inputs (structure only).

        A forward dependency pass over the dynamics' jaxpr, iterated to a fixed point
        (a state driven by an input-driven state is input-driven too). Conservative: an
        equation with any dependent input makes all its outputs dependent.
        """
        names = list(x0)

        def derivatives(u, *xs):
            dx = self.model.dynamics(dict(zip(names, xs, strict=True)), u)
            return tuple(dx.get(n, jnp.zeros_like(x)) for n, x in zip(names, xs, strict=True))

        jaxpr = jax.make_jaxpr(derivatives)(u, *(x0[n] for n in names)).jaxpr
        moved: set[str] = set()
        while True:
            tainted = {id(jaxpr.invars[0])}
            tainted |= {id(v) for n, v in zip(names, jaxpr.invars[1:], strict=True) if n in moved}
            for eqn in jaxpr.eqns:
                if any(id(v) in tainted for v in eqn.invars):  # literals are never tainted
                    tainted |= {id(v) for v in eqn.outvars}
            now = {n for n, v in zip(names, jaxpr.outvars, strict=True) if id(v) in tainted}
            if now <= moved:
                return frozenset(moved)
            moved |= now

    def replace(self, **changes: Any) -> OCP:
        """A copy with some fields changed (numbers or structure)."""
        import dataclasses

        return dataclasses.replace(self, **changes)


def _state_shapes(ocp: OCP) -> dict[str, tuple[int, ...]]:
    """Declared shape per state name, also under the base name of prefixed (iOCP) states."""
    shapes: dict[str, tuple[int, ...]] = {}
    for name, shape in ocp.state_spec().items():
        shapes[name] = tuple(shape)
        shapes.setdefault(name.rsplit("/", 1)[-1], tuple(shape))
    return shapes


def _owner_of(model: Primitive, state: str) -> str:
    for p in model.parts():
        spec = p.state_spec()
        if state in spec or any(n.rsplit("/", 1)[-1] == state for n in spec):
            return p.name
    return model.name


#: Structures whose use of ``u`` was checked (model treedef, n_u) -> None; bounded.
_INPUT_USE_CHECKED: dict[Any, None] = {}


def _check_input_use(ocp: OCP) -> None:
    """Refuse a part that reads ``u`` or ``u_prev`` without declaring ``input_names``.

    Traced once per model structure (a jaxpr dependency check of each undeclared part's
    functions), then a dictionary lookup: the MPC Builder composes OCPs every step.
    """
    undeclared = [p for p in ocp.model.parts() if p.input_names is None]
    if not undeclared:
        return
    key = (jax.tree.structure(ocp.model), ocp.n_u)
    if key in _INPUT_USE_CHECKED:
        return
    spec = {**ocp.model.required_states(), **ocp.model.state_spec()}
    x = {n: jnp.full(tuple(shape), 0.5, DTYPE) for n, shape in spec.items()}
    t = jnp.zeros((), DTYPE)
    dt = jnp.asarray(0.05, DTYPE)
    for p in undeclared:

        def outputs(u, up, p=p):
            s = Stage(x, u, up, dict(x), t, dt)
            return p.dynamics(x, u), p.cost(s), p.inequality(s), p.equality(s)

        u = jnp.zeros((ocp.n_u,), DTYPE)
        try:
            jaxpr = jax.make_jaxpr(outputs)(u, u).jaxpr
        except Exception as e:
            raise CompositionError(
                f"{p.name!r} cannot be evaluated with the OCP's {ocp.n_u} inputs: {e}"
            ) from e
        inputs = {id(v) for v in jaxpr.invars}
        used = any(id(v) in inputs for eqn in jaxpr.eqns for v in eqn.invars)
        used = used or any(id(v) in inputs for v in jaxpr.outvars)
        if used:
            raise CompositionError(
                f"{p.name!r} reads the input u but declares no input_names: set the class "
                f"attribute input_names (e.g. input_names = {ocp.input_names!r}) so that "
                "composition can check it against the model's input space"
            )
    if len(_INPUT_USE_CHECKED) >= 1024:
        _INPUT_USE_CHECKED.clear()
    _INPUT_USE_CHECKED[key] = None


def shift(us: Array) -> Array:
    """Warm start: drop the first input and repeat the last, ``û(k+1 | t-1)``."""
    return jnp.concatenate([us[1:], us[-1:]], axis=0)
