"""What the solvers share outside their maths: host-side checks and per-input defaults.

A public ``step`` validates what it is given in microseconds on the host and names the
culprit; inside ``jit`` its values are tracers, and the pure step runs unchecked. A
per-input number left unset (MPPI's noise, the shooting solver's step) defaults from the
OCP's input space: :func:`per_input_default`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

import jax
import numpy as np

from mpcbuilder._pytree import as_float, check_shape, is_concrete, per_input
from mpcbuilder.ocp import OCP
from mpcbuilder.primitive import INPUTS, Array


def traced(state: Any, x0: Mapping[str, Any]) -> bool:
    """Whether a solver's step is called inside a trace (cheap: the state and ``x0`` only)."""
    return isinstance(state.nominal, jax.core.Tracer) or any(
        isinstance(v, jax.core.Tracer) for v in x0.values()
    )


def check_inputs(owner: str, ocp: OCP, nominal: Any, u_prev: Any, device_too: bool = False) -> None:
    """Shapes of a solver state's inputs, and finiteness of those held on the host.

    Device arrays (what the solver itself returns) are not read back: that would wait on
    the device every step, and the solver never returns a non-finite input from finite
    data.
    """
    for name, value, shape in (
        ("nominal", nominal, (ocp.horizon, ocp.n_u)),
        ("u_prev", u_prev, (ocp.n_u,)),
    ):
        if value is None:
            continue
        check_shape(owner, name, value, shape)
        host = isinstance(value, np.ndarray) or (device_too and is_concrete(value))
        if host and not np.isfinite(np.asarray(value)).all():
            raise ValueError(f"{owner}: {name} is not finite ({np.asarray(value).tolist()})")


def checked_x0(
    owner: str,
    ocp: OCP,
    state: Any,
    x0: Mapping[str, Any],
    field: tuple[str, Any],
    check: bool,
) -> dict[str, Any]:
    """``x0`` as float arrays; with ``check``, first refuse a bad ``x0``, a bad state
    input or a per-input number ``field = (name, value)`` of the wrong length, naming
    it (``owner`` is ``"MPPI"`` or ``"Shooting"``)."""
    if not check:
        return {k: as_float(v) for k, v in x0.items()}
    x0 = ocp.check_x0(x0, f"{owner}.step")
    per_input(owner, field[0], field[1], ocp.n_u)
    check_inputs(f"{owner}.step", ocp, state.nominal, state.u_prev)
    return x0


def per_input_default(ocp: OCP, field: str, house: Any, fraction: float) -> Array:
    """A per-input number for ``ocp``: ``house`` for the paper's ``("a", "delta")``
    inputs, else ``fraction`` of each input's range ``u_max - u_min``.

    Raises:
      ValueError: the bounds are concrete and not finite (``field`` must be given then).
    """
    if ocp.model.input_names is not None and tuple(ocp.model.input_names) == INPUTS:
        return as_float(house)
    if is_concrete(ocp.u_min) and is_concrete(ocp.u_max):
        width = np.asarray(ocp.u_max, np.float32) - np.asarray(ocp.u_min, np.float32)
        if not np.isfinite(width).all():
            raise ValueError(
                f"{field}: no default for unbounded inputs of {ocp.model.name!r} "
                f"({ocp.input_names}); give it explicitly"
            )
        return (np.float32(fraction) * width).astype(np.float32)
    return fraction * (ocp.u_max - ocp.u_min)


class DefaultParams:
    """A solver's parameters with a per-input field filled in for each OCP's input space.

    The filled value is a host array (the same traced leaf an explicit value gives, so
    both compile to one program), computed once per input space and parameter object.

    Args:
      field: the parameter left as None (``"noise_std"``, ``"learning_rate"``).
      default: the field's value for an OCP (e.g. :func:`per_input_default` partially
        applied).
    """

    def __init__(self, field: str, default: Callable[[OCP], Array]) -> None:
        self.field = field
        self.default = default
        self._cache: dict[Any, tuple[Any, Any]] = {}

    def __call__(self, params: Any, ocp: OCP) -> Any:
        """``params`` with :attr:`field` set for ``ocp`` (``params`` itself if set)."""
        if getattr(params, self.field) is not None:
            return params
        names = ocp.model.input_names
        if names is not None and tuple(names) == INPUTS:
            key: Any = INPUTS
        else:
            key = (names, np.asarray(ocp.u_min).tobytes(), np.asarray(ocp.u_max).tobytes())
        cached = self._cache.get(key)
        if cached is None or cached[0] is not params:
            filled = dataclasses.replace(params, **{self.field: self.default(ocp)})
            cached = (params, filled)
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[key] = cached
        return cached[1]
