"""PyTorch peers: pytorch_mppi's ``MPPI`` class, and a hand-written step under torch.compile.

Both compute exactly the library's sample costs (see :mod:`benchmarks.peers`), float32,
on the CPU. Install them with ``pip install torch==2.13.0 pytorch-mppi`` (the ``bench``
extra); without torch every entry point here reports itself unavailable.

**pytorch_mppi** (:class:`PytorchMPPIRunner`) is configured for the same problem: K, N,
noise covariance ``diag(2.0, 0.01)``, λ, the input bounds U, ``U_init = 0``. Its
convention differs from the library's in one way that shapes the adapter: its
``running_cost(state, u, t)`` sees the state *after* ``dynamics`` (``x_{k+1}``), while the
library's stage ``k`` scores ``(x_k, u_k, u_{k-1})``. So the batched dynamics carries an
augmented state ``(K, 13)``: the next ego state and input, plus a record of stage ``k``
(``x_k``, ``θ̇_k`` and ``u_{k-1}``) that the running cost scores; ``terminal_state_cost``
scores ``x_N`` with ``u_{N-1}`` held. Left as pytorch_mppi does it (so the peer is the
library as its users run it): its shift appends ``u_init = 0`` where the library repeats
the last input, it adds its information-theoretic control cost ``λ uᵀΣ⁻¹ε`` to the
sample costs (one multiply-add per sample and step), and it has no "sample 0 is the
nominal" rule. None of these changes the work per step.

**torch.compile** (:class:`TorchCompiledRunner`) is the library's step algorithm written
by hand on flat ``(K,)`` tensors, the horizon loop unrolled in Python so inductor fuses
it; its cold compile (~15 s or more) is reported as its compile time. Inductor keeps
an on-disk cache (``/tmp/torchinductor_$USER``), so only the first run on a machine sees
the truly cold compile.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from benchmarks.peers import Numbers

try:  # optional: the `bench` extra
    import torch
except ImportError:  # pragma: no cover - exercised where torch is absent
    torch = None

try:
    import pytorch_mppi
except ImportError:  # pragma: no cover
    pytorch_mppi = None

#: Columns of pytorch_mppi's augmented state.
NX = 13
_X, _Y, _TH, _V, _AP, _DP = range(6)  # the state the next step starts from
_RX, _RY, _RTH, _RV, _RDTH, _RAP, _RDP = range(6, 13)  # record of stage k


def available() -> tuple[bool, str]:
    """Whether torch (for both runners) is importable, and why not."""
    if torch is None:
        return False, "torch is not installed (pip install torch==2.13.0 pytorch-mppi)"
    return True, ""


def pytorch_mppi_available() -> tuple[bool, str]:
    """Whether pytorch_mppi is importable, and why not."""
    ok, why = available()
    if not ok:
        return ok, why
    if pytorch_mppi is None:
        return False, "pytorch_mppi is not installed (pip install pytorch-mppi)"
    return True, ""


class _Consts:
    """The problem's numbers as float32 CPU tensors, plus the vehicles' Euler paths."""

    def __init__(self, n: Numbers):
        t = lambda v: torch.as_tensor(np.asarray(v, np.float32))  # noqa: E731
        self.n = n
        self.dt = t(n.dt)
        self.ql, self.qv = t(n.q_lat), t(n.q_lon)
        self.y_ref, self.v_ref = t(n.y_ref), t(n.v_ref)
        self.y_min, self.y_max = t(n.y_min), t(n.y_max)
        self.d_min, self.d_max = t(n.delta_min), t(n.delta_max)
        self.a_min, self.a_max = t(n.a_min), t(n.a_max)
        self.d_lc, self.gap_x, self.gap_v = t(n.d_lc), t(n.gap_x), t(n.gap_v)
        self.ax, self.bx = t(n.axes[0]), t(n.axes[1])
        self.l_f, self.l_r, self.mu = t(n.l_f), t(n.l_r), t(n.mu)
        self.u_min, self.u_max = t(n.u_min), t(n.u_max)
        self.std, self.lam = t(n.noise_std), t(n.temperature)
        # Vehicle positions at every stage k = 0..N, integrated with Euler in float32 as
        # the library does (sample-independent, so computed once).
        px, py = [np.asarray(n.pv_x, np.float32)], [np.asarray(n.pv_y, np.float32)]
        for _ in range(n.horizon):
            px.append(px[-1] + n.pv_vx * n.dt)
            py.append(py[-1] + n.pv_vy * n.dt)
        self.pv_x, self.pv_y = t(np.stack(px)), t(np.stack(py))  # (N + 1, S)
        self.ts = t(np.arange(n.horizon + 1, dtype=np.float32) * n.dt)
        self.n_slots = n.n_slots


def _kbm(c: _Consts, th, v, d):
    """Tan-free kinematic bicycle: ``(ẋ, ẏ, θ̇)`` for heading ``th``, speed ``v``, steer ``d``."""
    tb = (c.l_r / (c.l_f + c.l_r)) * torch.sin(d) / torch.cos(d)
    cos_b = torch.rsqrt(1.0 + tb * tb)
    sin_b = tb * cos_b
    cth, sth = torch.cos(th), torch.sin(th)
    return v * (cth * cos_b - sth * sin_b), v * (sth * cos_b + cth * sin_b), v * sin_b / c.l_r


def _stage_cost(c: _Consts, k: int, x, y, th, v, dth, a, d, ap, dp):
    """``C_k = J_k + μ·#{g_k > 0}`` of every sample at stage ``k`` (all ``(K,)``)."""
    dt, ql, qv = c.dt, c.ql, c.qv
    d_rate = (d - dp) / dt
    a_rate = (a - ap) / dt
    cost = (
        ql[0] * (y - c.y_ref) ** 2
        + ql[1] * th**2
        + ql[2] * dth**2
        + ql[3] * d**2
        + ql[4] * d_rate**2
        + qv[0] * (v - c.v_ref) ** 2
        + qv[1] * a**2
        + qv[2] * a_rate**2
    )
    count = (
        (c.y_min - y > 0).to(torch.float32)
        + (y - c.y_max > 0)
        + (c.d_min - d > 0)
        + (d - c.d_max > 0)
        + (c.a_min - a > 0)
        + (a - c.a_max > 0)
    )
    x_gap = c.gap_x + c.gap_v * c.ts[k]
    count = count + (c.d_lc - torch.abs(x[:, None] - x_gap) > 0).sum(1)
    if c.n_slots:
        ddx = x[:, None] - c.pv_x[k]
        ddy = y[:, None] - c.pv_y[k]
        r = torch.sqrt((ddx / c.ax) ** 2 + (ddy / c.bx) ** 2 + 1e-12)
        count = count + (c.ax * (1.0 - r) > 0).sum(1)
    return cost + c.mu * count


# ----- pytorch_mppi ----------------------------------------------------------------------
class _Model:
    """Batched dynamics / running cost / terminal cost in pytorch_mppi's signatures."""

    def __init__(self, c: _Consts):
        self.c = c

    def dynamics(self, s, u, t):
        c = self.c
        x, y, th, v = s[:, _X], s[:, _Y], s[:, _TH], s[:, _V]
        a, d = u[:, 0], u[:, 1]
        dx, dy, dth = _kbm(c, th, v, d)
        dt = c.dt
        return torch.stack(
            [
                x + dx * dt,
                y + dy * dt,
                th + dth * dt,
                v + a * dt,
                a,
                d,
                x,
                y,
                th,
                v,
                dth,
                s[:, _AP],
                s[:, _DP],
            ],
            dim=1,
        )

    def running_cost(self, s, u, t):
        # `s` is x_{k+1}; the record columns hold stage k's x_k, θ̇_k and u_{k-1}.
        return _stage_cost(
            self.c,
            t,
            s[:, _RX],
            s[:, _RY],
            s[:, _RTH],
            s[:, _RV],
            s[:, _RDTH],
            u[:, 0],
            u[:, 1],
            s[:, _RAP],
            s[:, _RDP],
        )

    def terminal_cost(self, states, actions):
        # states (1, K, N, NX): the last row's leading columns are x_N; u_{N-1} is held.
        c = self.c
        last, u = states[0, :, -1], actions[0, :, -1]
        x, y, th, v = last[:, _X], last[:, _Y], last[:, _TH], last[:, _V]
        a, d = u[:, 0], u[:, 1]
        _, _, dth = _kbm(c, th, v, d)
        return _stage_cost(c, c.n.horizon, x, y, th, v, dth, a, d, a, d)


def _initial_state(n: Numbers, u_prev) -> Any:
    s = np.zeros((NX,), np.float32)
    s[:4] = n.ego0
    s[_AP], s[_DP] = u_prev[0], u_prev[1]
    return torch.as_tensor(s)


class PytorchMPPIRunner:
    """pytorch_mppi's ``MPPI`` on the benchmark problem (eager PyTorch, CPU, float32)."""

    name = "pytorch_mppi"

    def __init__(self, nums: Numbers, num_samples: int, seed: int = 0):
        ok, why = pytorch_mppi_available()
        if not ok:
            raise RuntimeError(why)
        torch.manual_seed(seed)
        self.n = nums
        self.c = _Consts(nums)
        self.model = _Model(self.c)
        var = torch.as_tensor(np.asarray(nums.noise_std, np.float32) ** 2)
        self.mppi = pytorch_mppi.MPPI(
            self.model.dynamics,
            self.model.running_cost,
            NX,
            noise_sigma=torch.diag(var),
            num_samples=num_samples,
            horizon=nums.horizon,
            device="cpu",
            terminal_state_cost=self.model.terminal_cost,
            lambda_=float(nums.temperature),
            u_min=self.c.u_min,
            u_max=self.c.u_max,
            U_init=torch.zeros((nums.horizon, 2), dtype=torch.float32),
            step_dependent_dynamics=True,
        )
        self.state = _initial_state(nums, np.zeros(2, np.float32))
        self.compile_info = None

    def step(self) -> np.ndarray:
        """One ``MPPI.command`` (shift, sample, roll out, reweight); returns ``u0``."""
        with torch.no_grad():
            return self.mppi.command(self.state).numpy()

    def sample_costs(self, samples: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """pytorch_mppi's own rollout cost of given (clipped) sequences ``(K, N, 2)``."""
        with torch.no_grad():
            self.mppi.state = _initial_state(self.n, u_prev)
            perturbed = torch.as_tensor(np.asarray(samples, np.float32))
            cost, _, _ = self.mppi._compute_rollout_costs(perturbed)
        return cost.numpy()


# ----- a hand-written step, for torch.compile --------------------------------------------
def hand_sample_costs(c: _Consts, a_seq, d_seq, u_prev):
    """``Σ_k C_k`` on flat tensors; ``a_seq``/``d_seq`` are ``(N, K)``, ``u_prev`` ``(2,)``."""
    horizon, k_samples = a_seq.shape
    dt = c.dt
    ego = torch.as_tensor(np.asarray(c.n.ego0, np.float32))
    ones = torch.ones((k_samples,), dtype=torch.float32)
    x, y, th, v = ego[0] * ones, ego[1] * ones, ego[2] * ones, ego[3] * ones
    ap, dp = u_prev[0] * ones, u_prev[1] * ones
    total = torch.zeros((k_samples,), dtype=torch.float32)
    for k in range(horizon):  # unrolled: structure, traced once by dynamo
        a, d = a_seq[k], d_seq[k]
        dx, dy, dth = _kbm(c, th, v, d)
        total = total + _stage_cost(c, k, x, y, th, v, dth, a, d, ap, dp)
        x, y, th, v = x + dx * dt, y + dy * dt, th + dth * dt, v + a * dt
        ap, dp = a, d
    _, _, dth = _kbm(c, th, v, dp)
    return total + _stage_cost(c, horizon, x, y, th, v, dth, ap, dp, ap, dp)


def _hand_step(c: _Consts, nominal, u_prev, num_samples: int):
    nominal = torch.cat([nominal[1:], nominal[-1:]], dim=0)
    eps = torch.randn((num_samples, *nominal.shape), dtype=torch.float32) * c.std
    eps[0] = 0.0
    samples = torch.clamp(nominal[None] + eps, c.u_min, c.u_max)
    costs = hand_sample_costs(c, samples[:, :, 0].T, samples[:, :, 1].T, u_prev)
    costs = torch.nan_to_num(costs, nan=3.0e38, posinf=3.0e38, neginf=-3.0e38)
    w = torch.exp(-(costs - costs.min()) / c.lam)
    w = w / w.sum()
    new = torch.einsum("k,knm->nm", w, samples)
    return new


class TorchCompiledRunner:
    """The hand-written step under ``torch.compile``; the first call is the compile."""

    name = "torch_compile"

    def __init__(self, nums: Numbers, num_samples: int, seed: int = 0, compile: bool = True):
        ok, why = available()
        if not ok:
            raise RuntimeError(why)
        torch.manual_seed(seed)
        self.c = _Consts(nums)
        self.k = num_samples
        self.nominal = torch.zeros((nums.horizon, 2), dtype=torch.float32)
        self.u_prev = torch.zeros((2,), dtype=torch.float32)
        fn = lambda nom, up: _hand_step(self.c, nom, up, self.k)  # noqa: E731
        # fallback_random: inductor's own CPU random lowering regenerates the noise inside
        # every kernel that reads it (measured: 15 ms per step at K = 1024 instead of
        # ~1 ms); calling aten's randn keeps one draw per step, as eager PyTorch does.
        options = {"fallback_random": True}
        self._fn = torch.compile(fn, dynamic=False, options=options) if compile else fn
        t0 = time.perf_counter()
        self.step()  # the cold compile happens on the first call
        self.compile_info = {
            "trace_s": None,
            "lower_s": None,
            "compile_s": time.perf_counter() - t0,
        }

    def step(self) -> np.ndarray:
        with torch.no_grad():
            self.nominal = self._fn(self.nominal, self.u_prev)
            self.u_prev = self.nominal[0]
            return self.u_prev.numpy()


def hand_costs(nums: Numbers, samples: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
    """The hand-written (eager) torch sample costs, for the peer test."""
    c = _Consts(nums)
    s = torch.as_tensor(np.asarray(samples, np.float32))
    with torch.no_grad():
        out = hand_sample_costs(c, s[:, :, 0].T, s[:, :, 1].T, torch.as_tensor(u_prev))
    return out.numpy()
