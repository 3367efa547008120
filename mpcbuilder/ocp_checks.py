"""The host-side checks of an OCP: its numbers, its parts' use of ``u``, a measured ``x0``.

Run on concrete values before any compiled code (tracers pass: an OCP may be built
inside ``jit``), so that a bad number is named where it was given instead of surfacing
as a broadcasting error inside ``jit`` or as a finite random-looking input.
:class:`~mpcbuilder.OCP` calls :func:`check_numbers` and :func:`check_input_use` at
construction and :func:`checked_x0` from :meth:`~mpcbuilder.OCP.check_x0`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpcbuilder._pytree import DTYPE, as_float, is_concrete
from mpcbuilder.primitive import CompositionError, Primitive, Stage


def check_numbers(ocp: Any, names: tuple[str, ...] | None) -> None:
    """Host-side checks of the concrete numbers (tracers pass: the OCP may be built
    inside ``jit``)."""
    who = f"OCP of {ocp.model.name!r}"
    if is_concrete(ocp.dt):
        dt = np.asarray(ocp.dt)
        if dt.shape != () or not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"{who}: dt must be a positive finite scalar, got {dt.tolist()}")
    n_u = len(names) if names is not None else None
    for field in ("u_min", "u_max"):
        value = getattr(ocp, field)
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
            object.__setattr__(ocp, field, np.full((n_u,), value, np.float32))
        got = tuple(np.shape(getattr(ocp, field)))
        if got != (n_u,):
            raise ValueError(
                f"OCP.{field} must have shape {(n_u,)}, one value per input "
                f"{ocp.input_names if names is not None else ''} of "
                f"{ocp.model.name!r}, got {got}"
            )
    lo, hi = ocp.u_min, ocp.u_max
    if is_concrete(lo) and is_concrete(hi) and np.shape(lo) == np.shape(hi):
        bad = np.flatnonzero(np.asarray(lo) > np.asarray(hi))
        if bad.size:
            i = int(bad[0])
            label = names[i] if names is not None else f"u[{i}]"
            raise ValueError(
                f"{who}: u_min > u_max for input {label!r} "
                f"({float(np.asarray(lo)[i])} > {float(np.asarray(hi)[i])})"
            )


def checked_x0(ocp: Any, x0: Mapping[str, Any], owner: str, finite: bool) -> dict:
    """``x0`` as float32 host arrays, checked on the host (see :meth:`~mpcbuilder.OCP.check_x0`)."""
    if not isinstance(x0, Mapping):
        raise TypeError(f"{owner}: x0 must be a mapping {{state name: value}}, got {x0!r}")
    shapes = state_shapes(ocp)
    out = {}
    for name, value in x0.items():
        try:
            a = as_float(value)
        except (TypeError, ValueError) as e:
            raise TypeError(
                f"{owner}: x0[{name!r}] must be a number, got {value!r} ({type(value).__name__})"
            ) from e
        if not isinstance(a, (np.ndarray, jax.Array)):
            raise TypeError(
                f"{owner}: x0[{name!r}] must be a number, got {value!r} ({type(value).__name__})"
            )
        if is_concrete(a):
            shape = shapes.get(name)
            if shape is not None:
                try:
                    ok = np.broadcast_shapes(np.shape(a), shape) == shape
                except ValueError:
                    ok = False
                if not ok:
                    owner_p = owner_of(ocp.model, name)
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


def state_shapes(ocp: Any) -> dict[str, tuple[int, ...]]:
    """Declared shape per state name, also under the base name of prefixed (iOCP) states."""
    shapes: dict[str, tuple[int, ...]] = {}
    for name, shape in ocp.state_spec().items():
        shapes[name] = tuple(shape)
        shapes.setdefault(name.rsplit("/", 1)[-1], tuple(shape))
    return shapes


def owner_of(model: Primitive, state: str) -> str:
    """The name of the part of ``model`` that owns ``state`` (iOCP prefixes ignored)."""
    for p in model.parts():
        spec = p.state_spec()
        if state in spec or any(n.rsplit("/", 1)[-1] == state for n in spec):
            return p.name
    return model.name


#: Structures whose use of ``u`` was checked (model treedef, n_u) -> None; bounded.
_INPUT_USE_CHECKED: dict[Any, None] = {}


def check_input_use(ocp: Any) -> None:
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
