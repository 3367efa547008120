"""The rollout of an OCP: forward Euler over the horizon, one stage function mapped over it.

``x_{k+1} = x_k + f(x_k, u_k) Δτ``: stages ``k < N`` see ``(x_k, u_k, u_{k-1})``, the
terminal stage ``k = N`` sees ``x_N`` with the last input held (zero-order hold).
:func:`scan_stages` is the one rollout every method of :class:`~mpcbuilder.OCP` (and
every solver) uses; :func:`euler_stage` and :func:`terminal_stage` are its steps, shared
with the batched sample costs (:mod:`mpcbuilder.sample_costs`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from mpcbuilder._pytree import DTYPE, check_shape, one_vector
from mpcbuilder.primitive import Array, Stage


def scan_stages(
    ocp: Any,
    x0: Mapping[str, Any],
    us: Array,
    u_prev: Array | None,
    per_stage_of: Callable[[Any, Any], Callable[[Stage], Any]],
    extra: Any = None,
) -> Any:
    """Roll ``ocp`` out over ``us`` and map a stage function over stages ``0..N``.

    ``per_stage`` is built inside the loop from the OCP's numbers (and ``extra``'s, e.g.
    a :class:`~mpcbuilder.Penalty`), passed in as one vector
    (:func:`mpcbuilder._pytree.one_vector`): ``per_stage_of(ocp, extra)``. Returns its
    outputs stacked on a leading axis of length ``N + 1``.
    """
    x0 = ocp.initial_state(x0)
    us = jnp.asarray(us, DTYPE)
    check_shape("rollout", "us", us, (ocp.horizon, ocp.n_u))
    u_prev = jnp.zeros_like(us[0]) if u_prev is None else jnp.asarray(u_prev, DTYPE)

    # The carry and each stage's outputs travel as one flat vector: XLA:CPU then moves
    # one buffer per step instead of one per state and output (a copy and an update
    # kernel each, which dominate a single unbatched rollout).
    flat_x0, unravel_x = ravel_pytree(x0)
    numbers, unravel = one_vector((ocp, extra))

    def body(carry, inputs):
        flat_x, up = carry
        u, t = inputs
        loop_ocp, ex = unravel(numbers)  # see _pytree.one_vector
        x_next, out = euler_stage(loop_ocp, unravel_x(flat_x), up, u, t, per_stage_of(loop_ocp, ex))
        return (ravel_pytree(x_next)[0], u), ravel_pytree(out)[0]

    (flat_n, u_last), flat_outs = jax.lax.scan(body, (flat_x0, u_prev), (us, stage_times(ocp)))
    terminal = terminal_stage(ocp, unravel_x(flat_n), u_last, per_stage_of(ocp, extra))
    _, unravel_out = ravel_pytree(terminal)  # a stage's outputs: the terminal's structure
    outs = jax.vmap(unravel_out)(flat_outs)
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b[None]]), outs, terminal)


def stage_times(ocp: Any) -> Array:
    """``t_k = k Δτ`` for the stages ``k < N``."""
    return jnp.arange(ocp.horizon, dtype=DTYPE) * ocp.dt


def euler_stage(ocp: Any, x, up, u, t, per_stage):
    """One Euler step of one sample: ``(x_{k+1}, per_stage(stage_k))``."""
    dx = ocp.model.dynamics(x, u)
    out = per_stage(Stage(x, u, up, dx, t, ocp.dt))
    x_next = {n: x[n] + dx[n] * ocp.dt if n in dx else x[n] for n in x}
    return x_next, out


def terminal_stage(ocp: Any, x, u_last, per_stage):
    """The terminal stage ``k = N``: ``x_N`` with the last input held."""
    dx = ocp.model.dynamics(x, u_last)
    return per_stage(Stage(x, u_last, u_last, dx, ocp.horizon * ocp.dt, ocp.dt, True))
