"""Host-side checks shared by the solvers' public steps (before any compiled code runs).

A public ``step`` validates what it is given in microseconds on the host and names the
culprit; inside ``jit`` its values are tracers, and the pure step runs unchecked.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax
import numpy as np

from mpcbuilder._pytree import as_float, check_shape, is_concrete, per_input
from mpcbuilder.ocp import OCP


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
