"""A hand-fused JAX MPPI step of the benchmark problem: the "abstraction overhead" reference.

Exactly the library's maths (see :mod:`benchmarks.peers`) and exactly its algorithm —
the same PRNG (:mod:`mpcbuilder.noise`, Threefry-2x32 unrolled: what a hand-writer
on XLA:CPU would pick after timing ``jax.random``'s rolled loop), key handling and noise
layout ``(N, 2, K)``, sample 0 kept at the nominal,
the same clip, weights and update — written the way one would by hand for this one
problem: flat ``(K,)`` arrays per state component, no primitives, no dicts, no
concatenated constraint vectors, the constraint count summed directly. Every number is
a traced argument (nothing is constant-folded), as in the library, and it compiles with the
library's XLA options (:mod:`mpcbuilder.compiler`), so the two compile to comparable
programs and the ratio library / this is what the composition costs.

It returns only what a controller needs (``u0`` and the next solver state); the library
additionally returns the nominal's predicted trajectory and cost statistics, and the
suite's breakdown case measures what those cost.

Example:
  >>> from benchmarks.problem import paper_problem
  >>> from benchmarks.peers import numbers
  >>> r = Runner(numbers(paper_problem()), num_samples=64)
  >>> r.step().shape
  (2,)
"""

from __future__ import annotations

import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.peers import Numbers
from mpcbuilder import noise
from mpcbuilder.compiler import compiler_options
from mpcbuilder.trig import sin_cos

F32 = jnp.float32
_HUGE = 3.0e38  # same stand-in for non-finite costs as the library


def params(nums: Numbers) -> dict[str, jax.Array]:
    """Every number as a strongly typed float32 array (traced leaves of the jitted step)."""
    out = {}
    for f in (
        "ego0",
        "pv_x",
        "pv_y",
        "pv_vx",
        "pv_vy",
        "gap_x",
        "gap_v",
        "dt",
        "y_ref",
        "v_ref",
        "q_lat",
        "q_lon",
        "y_min",
        "y_max",
        "delta_min",
        "delta_max",
        "d_lc",
        "a_min",
        "a_max",
        "axes",
        "l_f",
        "l_r",
        "mu",
        "u_min",
        "u_max",
        "noise_std",
        "temperature",
    ):
        out[f] = jnp.asarray(np.asarray(getattr(nums, f), np.float32))
    return out


def _stage(p, x, y, th, v, a, d, ap, dp, t, pvx, pvy, trig):
    """Stage cost ``C_k`` of every sample and the ego derivatives (all ``(K,)``)."""
    dt = p["dt"]
    # Kinematic bicycle, tan-free form (the library's KinematicBicycle.dynamics).
    sin_d, cos_d = sin_cos(d, trig)
    tb = (p["l_r"] / (p["l_f"] + p["l_r"])) * sin_d / cos_d
    cos_b = jax.lax.rsqrt(1.0 + tb * tb)
    sin_b = tb * cos_b
    s, c = sin_cos(th, trig)
    dx = v * (c * cos_b - s * sin_b)
    dy = v * (s * cos_b + c * sin_b)
    dth = v * sin_b / p["l_r"]
    ql, qv = p["q_lat"], p["q_lon"]
    d_rate = (d - dp) / dt
    a_rate = (a - ap) / dt
    cost = (
        ql[0] * (y - p["y_ref"]) ** 2
        + ql[1] * th**2
        + ql[2] * dth**2
        + ql[3] * d**2
        + ql[4] * d_rate**2
        + qv[0] * (v - p["v_ref"]) ** 2
        + qv[1] * a**2
        + qv[2] * a_rate**2
    )

    def viol(g):
        return (g > 0).astype(F32)

    n = (
        viol(p["y_min"] - y)
        + viol(y - p["y_max"])
        + viol(p["delta_min"] - d)
        + viol(d - p["delta_max"])
        + viol(p["a_min"] - a)
        + viol(a - p["a_max"])
    )
    # LaneChange's two target-lane gap vehicles, predicted at constant speed.
    x_gap = p["gap_x"] + p["gap_v"] * t
    n = n + jnp.sum(viol(p["d_lc"] - jnp.abs(x[:, None] - x_gap)), axis=1)
    if pvx.shape[0]:  # static: the slot count is structure
        ax, bx = p["axes"][0], p["axes"][1]
        ddx = x[:, None] - pvx
        ddy = y[:, None] - pvy
        r = jnp.sqrt((ddx / ax) ** 2 + (ddy / bx) ** 2 + 1e-12)
        n = n + jnp.sum(viol(ax * (1.0 - r)), axis=1)
    return cost + p["mu"] * n, dx, dy, dth


def sample_costs(
    p: dict[str, jax.Array], samples: jax.Array, u_prev: jax.Array, trig: str = "xla"
) -> jax.Array:
    """``Σ_k C_k`` of each clipped input sequence; ``samples`` is ``(K, N, 2)``."""
    return _time_major_costs(p, samples[:, :, 0].T, samples[:, :, 1].T, u_prev, trig)


def _time_major_costs(p, a_seq: jax.Array, d_seq: jax.Array, u_prev: jax.Array, trig: str):
    """The costs from ``(N, K)`` acceleration and steering rows (one contiguous row a step)."""
    horizon, k_samples = a_seq.shape
    dt = p["dt"]
    ts = jnp.arange(horizon, dtype=F32) * dt
    ones = jnp.ones((k_samples,), F32)
    e = p["ego0"]
    carry0 = (
        e[0] * ones,
        e[1] * ones,
        e[2] * ones,
        e[3] * ones,
        u_prev[0] * ones,
        u_prev[1] * ones,
        p["pv_x"],
        p["pv_y"],
        jnp.zeros((k_samples,), F32),
    )

    def body(carry, inputs):
        x, y, th, v, ap, dp, pvx, pvy, total = carry
        a, d, t = inputs
        c, dx, dy, dth = _stage(p, x, y, th, v, a, d, ap, dp, t, pvx, pvy, trig)
        nxt = (
            x + dx * dt,
            y + dy * dt,
            th + dth * dt,
            v + a * dt,
            a,
            d,
            pvx + p["pv_vx"] * dt,
            pvy + p["pv_vy"] * dt,
            total + c,
        )
        return nxt, None

    (x, y, th, v, ap, dp, pvx, pvy, total), _ = jax.lax.scan(body, carry0, (a_seq, d_seq, ts))
    # Terminal stage: x_N with u_{N-1} held, so the rate terms vanish.
    c, _, _, _ = _stage(p, x, y, th, v, ap, dp, ap, dp, horizon * dt, pvx, pvy, trig)
    return total + c


def step(
    p: dict[str, jax.Array],
    nominal: jax.Array,
    u_prev: jax.Array,
    key: jax.Array,
    num_samples: int,
    trig: str = "xla",
) -> tuple[jax.Array, tuple[jax.Array, jax.Array, jax.Array]]:
    """One MPPI step, the library's algorithm; returns ``u0`` and ``(nominal, u_prev, key)``."""
    key, sub = noise.split(key)
    nominal = jnp.concatenate([nominal[1:], nominal[-1:]], axis=0)
    horizon, n_u = nominal.shape
    # The library's draws (N, n_u, K) with the same key, split into one (N, K) row
    # stack per input, the sample axis last.
    z = noise.normal(sub, (horizon, n_u, num_samples), F32)
    z = jnp.where(jax.lax.broadcasted_iota(jnp.int32, z.shape, 2) == 0, 0.0, z)
    a_seq, d_seq = (
        jnp.clip(nominal[:, i, None] + p["noise_std"][i] * z[:, i, :], p["u_min"][i], p["u_max"][i])
        for i in range(n_u)
    )
    costs = _time_major_costs(p, a_seq, d_seq, u_prev, trig)
    costs = jnp.nan_to_num(costs, nan=_HUGE, posinf=_HUGE, neginf=-_HUGE)
    w = jnp.exp(-(costs - jnp.min(costs)) / p["temperature"])
    w = w / jnp.sum(w)
    new = jnp.stack([a_seq @ w, d_seq @ w], axis=1)
    return new[0], (new, new[0], key)


class Runner:
    """The fused step for one problem and K: AOT-compiled, timed stage by stage.

    Attributes:
      compile_info: ``{"trace_s", "lower_s", "compile_s"}`` of the step.
    """

    name = "jax_fused"

    def __init__(self, nums: Numbers, num_samples: int, seed: int = 0):
        self.p = params(nums)
        self.state = (
            jnp.zeros((nums.horizon, 2), F32),
            jnp.zeros((2,), F32),
            jax.random.key(seed),
        )
        # The library's XLA options (mpcbuilder.compiler): same compiler, same settings, so
        # the ratio to this step is the cost of the abstraction and nothing else.
        fn = jax.jit(
            step, static_argnames=("num_samples", "trig"), compiler_options=compiler_options()
        )
        t0 = time.perf_counter()
        traced = fn.trace(self.p, *self.state, num_samples=num_samples, trig=nums.trig)
        t1 = time.perf_counter()
        lowered = traced.lower()
        t2 = time.perf_counter()
        self._compiled = lowered.compile()
        t3 = time.perf_counter()
        self.compile_info = {"trace_s": t1 - t0, "lower_s": t2 - t1, "compile_s": t3 - t2}

    def step(self) -> np.ndarray:
        """One step; only ``u0`` comes back to the host."""
        u0, self.state = self._compiled(self.p, *self.state)
        return np.asarray(u0)


def jitted_sample_costs(nums: Numbers) -> Any:
    """``samples (K, N, 2), u_prev (2,) -> costs (K,)`` for the peer test and breakdown."""
    p = params(nums)
    fn = jax.jit(sample_costs, static_argnames="trig", compiler_options=compiler_options())
    return lambda samples, u_prev: fn(
        p, jnp.asarray(samples, F32), jnp.asarray(u_prev, F32), trig=nums.trig
    )
