"""K samples' MPPI costs in one pass: the scan over the horizon outside, the samples inside.

:func:`mppi_costs` is :meth:`mpcbuilder.OCP.mppi_costs`: ``Σ_k C_k`` of K input sequences,
equal to mapping :meth:`~mpcbuilder.OCP.mppi_cost` over them but laid out for speed
(sample axis last, the states the inputs never reach kept unbatched, found by
:func:`input_driven_states`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp

from mpcbuilder._pytree import DTYPE, check_shape, one_vector
from mpcbuilder.primitive import Array
from mpcbuilder.rollout import euler_stage, stage_times, terminal_stage


def mppi_costs(
    ocp: Any,
    x0: Mapping[str, Any],
    samples: Array | tuple[Array, ...],
    u_prev: Array | None,
    penalty: Any,
) -> Array:
    """``Σ_k C_k`` of K input sequences under ``penalty`` (see :meth:`~mpcbuilder.OCP.mppi_costs`).

    The scan over the horizon is outside, the map over samples inside, with the sample
    axis last, so every state component is one contiguous ``(K,)`` row per step and the
    stage costs accumulate in the carry.
    """
    rows = input_rows(ocp, samples)
    k = rows[0].shape[-1]
    x0 = ocp.initial_state(x0)
    u_prev = jnp.zeros((ocp.n_u,), DTYPE) if u_prev is None else jnp.asarray(u_prev, DTYPE)
    # States the inputs never reach (surrounding vehicles at constant velocity) are the
    # same for every sample: keep them unbatched, one (n_slots,) row instead of K.
    moved = input_driven_states(ocp, x0, u_prev)
    axes = {n: -1 if n in moved else None for n in x0}
    x0 = {
        n: jnp.broadcast_to(v[..., None], (*v.shape, k)) if n in moved else v for n, v in x0.items()
    }
    numbers, unravel = one_vector((ocp, penalty))

    def body(carry, inputs):
        x, up, total = carry
        u, t = inputs
        loop_ocp, pen = unravel(numbers)
        step = jax.vmap(
            lambda x, up, u, t: euler_stage(
                loop_ocp,
                x,
                jnp.stack(up),
                jnp.stack(u),
                t,
                lambda s: loop_ocp.mppi_stage_cost(s, pen),
            ),
            in_axes=(axes, -1, -1, None),
            out_axes=(axes, -1),
        )
        x_next, c = step(x, up, u, t)
        return (x_next, u, total + c), None

    stage_cost = lambda s: ocp.mppi_stage_cost(s, penalty)  # noqa: E731

    u_prev = tuple(jnp.broadcast_to(u_prev[i], (k,)) for i in range(ocp.n_u))
    carry = (x0, u_prev, jnp.zeros((k,), DTYPE))
    (x_n, u_last, total), _ = jax.lax.scan(body, carry, (rows, stage_times(ocp)))
    u_last = jnp.stack(u_last)
    terminal = jax.vmap(
        lambda x, u: terminal_stage(ocp, x, u, stage_cost), in_axes=(axes, -1), out_axes=-1
    )(x_n, u_last)
    return total + terminal


def input_rows(ocp: Any, samples: Array | tuple[Array, ...]) -> tuple[Array, ...]:
    """``samples`` as one ``(N, K)`` array per input.

    Each input travels as its own row stack into the scan, stacked into ``u`` only
    inside the vmapped stage: a ``(2, K)`` slice of the samples read twice (``u[0]``,
    ``u[1]``) makes XLA outline the read, and LLVM then leaves the whole stage kernel
    unvectorised.
    """
    if isinstance(samples, (tuple, list)):
        rows = tuple(jnp.asarray(r, DTYPE) for r in samples)
        if len(rows) != ocp.n_u:
            raise ValueError(f"mppi_costs: {len(rows)} input rows for n_u = {ocp.n_u}")
        for i, r in enumerate(rows):
            check_shape("mppi_costs", f"samples[{i}]", r, (ocp.horizon, rows[0].shape[-1]))
        return rows
    samples = jnp.asarray(samples, DTYPE)
    check_shape("mppi_costs", "samples", samples, (ocp.horizon, ocp.n_u, samples.shape[-1]))
    return tuple(samples[:, i, :] for i in range(ocp.n_u))


def input_driven_states(ocp: Any, x0: Mapping[str, Array], u: Array) -> frozenset[str]:
    """Names of the states whose trajectory depends on the inputs (structure only).

    A forward dependency pass over the dynamics' jaxpr, iterated to a fixed point
    (a state driven by an input-driven state is input-driven too). Conservative: an
    equation with any dependent input makes all its outputs dependent.
    """
    names = list(x0)

    def derivatives(u, *xs):
        dx = ocp.model.dynamics(dict(zip(names, xs, strict=True)), u)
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
