"""A hand-written NumPy MPPI of the benchmark problem, vectorised over the K samples.

Exactly the library's maths (see :mod:`benchmarks.peers`) in float32: flat ``(K,)``
arrays per state component, a Python loop over the N + 1 stages (each iteration is a
handful of whole-batch NumPy calls), the surrounding vehicles as ``(K, S)`` broadcasts.
The step is the library's algorithm (shift, Gaussian noise, sample 0 kept at the
nominal, clip, weights ``exp(-(S - min S)/λ)``, weighted mean); the noise comes from
NumPy's PCG64 generator, so only the sample costs, not the noise, match the library.

Example:
  >>> from benchmarks.problem import paper_problem
  >>> from benchmarks.peers import numbers
  >>> Runner(numbers(paper_problem()), num_samples=64).step().shape
  (2,)
"""

from __future__ import annotations

import numpy as np

from benchmarks.peers import Numbers

F32 = np.float32


def _stage(n: Numbers, x, y, th, v, a, d, ap, dp, t, pvx, pvy):
    """Stage cost ``C_k`` of every sample and the ego derivatives."""
    dt = n.dt
    tb = (n.l_r / (n.l_f + n.l_r)) * np.sin(d) / np.cos(d)
    cos_b = F32(1.0) / np.sqrt(F32(1.0) + tb * tb)
    sin_b = tb * cos_b
    c, s = np.cos(th), np.sin(th)
    dx = v * (c * cos_b - s * sin_b)
    dy = v * (s * cos_b + c * sin_b)
    dth = v * sin_b / n.l_r
    ql, qv = n.q_lat, n.q_lon
    d_rate = (d - dp) / dt
    a_rate = (a - ap) / dt
    cost = (
        ql[0] * (y - n.y_ref) ** 2
        + ql[1] * th**2
        + ql[2] * dth**2
        + ql[3] * d**2
        + ql[4] * d_rate**2
        + qv[0] * (v - n.v_ref) ** 2
        + qv[1] * a**2
        + qv[2] * a_rate**2
    )
    count = (
        (n.y_min - y > 0).astype(F32)
        + (y - n.y_max > 0)
        + (n.delta_min - d > 0)
        + (d - n.delta_max > 0)
        + (n.a_min - a > 0)
        + (a - n.a_max > 0)
    )
    x_gap = n.gap_x + n.gap_v * t
    count += np.sum(n.d_lc - np.abs(x[:, None] - x_gap) > 0, axis=1, dtype=F32)
    if pvx.shape[0]:
        ax, bx = n.axes[0], n.axes[1]
        ddx = x[:, None] - pvx
        ddy = y[:, None] - pvy
        r = np.sqrt((ddx / ax) ** 2 + (ddy / bx) ** 2 + F32(1e-12))
        count += np.sum(ax * (F32(1.0) - r) > 0, axis=1, dtype=F32)
    return cost + n.mu * count, dx, dy, dth


def sample_costs(n: Numbers, samples: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
    """``Σ_k C_k`` of each clipped input sequence; ``samples`` is ``(K, N, 2)`` float32."""
    samples = np.asarray(samples, F32)
    k_samples, horizon, _ = samples.shape
    dt = n.dt
    # (N, K) rows make every per-step slice contiguous.
    a_seq = np.ascontiguousarray(samples[:, :, 0].T)
    d_seq = np.ascontiguousarray(samples[:, :, 1].T)
    x, y, th, v = (np.full((k_samples,), e, F32) for e in n.ego0)
    ap = np.full((k_samples,), u_prev[0], F32)
    dp = np.full((k_samples,), u_prev[1], F32)
    pvx, pvy = n.pv_x.copy(), n.pv_y.copy()
    total = np.zeros((k_samples,), F32)
    for k in range(horizon):
        a, d = a_seq[k], d_seq[k]
        t = F32(k) * dt
        c, dx, dy, dth = _stage(n, x, y, th, v, a, d, ap, dp, t, pvx, pvy)
        total += c
        x, y, th, v = x + dx * dt, y + dy * dt, th + dth * dt, v + a * dt
        pvx, pvy = pvx + n.pv_vx * dt, pvy + n.pv_vy * dt
        ap, dp = a, d
    # Terminal stage: x_N with u_{N-1} held (zero rates).
    c, _, _, _ = _stage(n, x, y, th, v, ap, dp, ap, dp, F32(horizon) * dt, pvx, pvy)
    return total + c


class Runner:
    """The NumPy MPPI step for one problem and K (no compilation)."""

    name = "numpy"

    def __init__(self, nums: Numbers, num_samples: int, seed: int = 0):
        self.n = nums
        self.k = num_samples
        self.rng = np.random.default_rng(seed)
        self.nominal = np.zeros((nums.horizon, 2), F32)
        self.u_prev = np.zeros((2,), F32)
        self.std = np.asarray(nums.noise_std, F32)
        self.lo = np.asarray(nums.u_min, F32)
        self.hi = np.asarray(nums.u_max, F32)
        self.compile_info = None

    def step(self) -> np.ndarray:
        nominal = np.concatenate([self.nominal[1:], self.nominal[-1:]], axis=0)
        eps = self.rng.standard_normal((self.k, *nominal.shape), dtype=F32) * self.std
        eps[0] = 0.0
        samples = np.clip(nominal[None] + eps, self.lo, self.hi)
        costs = sample_costs(self.n, samples, self.u_prev)
        costs = np.nan_to_num(costs, nan=3.0e38, posinf=3.0e38, neginf=-3.0e38)
        w = np.exp(-(costs - costs.min()) / self.n.temperature)
        w /= w.sum()
        new = np.tensordot(w, samples, axes=1).astype(F32)
        self.nominal, self.u_prev = new, new[0]
        return new[0]
