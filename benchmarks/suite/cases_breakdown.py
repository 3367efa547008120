"""The ``breakdown`` case: where a step's time goes (noise, sample costs, extras, dispatch)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.peers import jax_fused, numbers
from benchmarks.problem import HORIZON, paper_problem
from benchmarks.suite.harness import Context, host_x0, make_row, measure
from benchmarks.suite.settings import LIBRARY
from benchmarks.suite.timing import aot_compile, time_calls
from mpcbuilder import Penalty
from mpcbuilder import noise as mpcbuilder_noise
from mpcbuilder.compiler import compiler_options


def case_breakdown(ctx: Context) -> None:
    """Where a step's time goes, library vs fused, at one K (same noise layout)."""
    k = ctx.s.breakdown_k
    p = paper_problem()
    nums = numbers(p)
    point = {"K": k, "N": HORIZON, "slots": 6}
    std = jnp.asarray(nums.noise_std)
    key = jax.random.key(0)
    samples = jnp.asarray(
        np.clip(
            np.random.default_rng(0).standard_normal((k, HORIZON, 2)).astype(np.float32)
            * nums.noise_std,
            nums.u_min,
            nums.u_max,
        )
    )
    u_prev = jnp.zeros((2,), jnp.float32)
    x0 = host_x0(p.x0)
    penalty = Penalty()

    def noise(key):
        # What the step draws (mpcbuilder.noise) and how it scales them, one row stack per
        # input (scaling the (N, 2, K) block by a broadcast std instead made XLA:CPU fuse
        # the hash into an unvectorised kernel: 10x slower). jax.random.normal's rolled
        # Threefry loop is 2-3x slower on XLA:CPU, which is why the library does not use it.
        z = mpcbuilder_noise.normal(key, (HORIZON, 2, k), jnp.float32)
        return tuple(std[i] * z[:, i, :] for i in range(2))

    def lib_costs(ocp, x0, samples, u_prev):
        # The library's batched evaluation on one (N, K) row stack per input, as MPPI
        # passes them.
        rows = tuple(samples[:, :, i].T for i in range(samples.shape[-1]))
        return ocp.mppi_costs(x0, rows, u_prev, penalty)

    def lib_nominal_extras(ocp, x0, us, u_prev):
        # What mppi_step computes besides the K sample costs: the new nominal's
        # trajectory and its cost, two more single-sequence rollouts.
        return ocp.rollout(x0, us, u_prev), ocp.mppi_cost(x0, us, u_prev, penalty)

    fused_p = jax_fused.params(nums)
    # Compiled as the library compiles its steps (mpcbuilder.compiler), so the pieces add
    # up to the steps measured below.
    jit = functools.partial(jax.jit, compiler_options=compiler_options())
    pieces = [
        ("noise (threefry normal, N×2×K)", jit(noise), (key,)),
        ("sample costs: library mppi_costs", jit(lib_costs), (p.ocp, x0, samples, u_prev)),
        ("sample costs: jax_fused", jit(jax_fused.sample_costs), (fused_p, samples, u_prev)),
        (
            "library extras: nominal rollout + cost",
            jit(lib_nominal_extras),
            (p.ocp, x0, samples[0], u_prev),
        ),
    ]
    for label, fn, args in pieces:
        ctx.progress(label)
        compiled, info = aot_compile(fn, *args)
        ctx.rows.append(
            make_row(
                ctx.case,
                {**point, "part": label},
                LIBRARY if "fused" not in label else "jax_fused",
                info,
                time_calls(lambda c=compiled, a=args: jax.block_until_ready(c(*a)), ctx.s),
            )
        )
    lib = measure(ctx, LIBRARY, k)
    runner = lib.get("_runner")
    if runner is not None:
        ctx.progress("library step without Python dispatch (AOT executable)")
        aot = time_calls(runner.step_aot, ctx.s)
        ctx.rows.append(
            make_row(
                ctx.case,
                {**point, "part": "library step, AOT call (no dispatch)"},
                LIBRARY,
                None,
                aot,
            )
        )
        ctx.rows.append(
            {**lib, "case": ctx.case, "point": {**point, "part": "library step, public"}}
        )
    fused = measure(ctx, "jax_fused", k)
    ctx.rows.append({**fused, "case": ctx.case, "point": {**point, "part": "fused step"}})
