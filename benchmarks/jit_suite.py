"""The jit benchmark suite: mpcbuilder's MPPI next to its peers, on the paper's OCP.

``python -m benchmarks`` runs every case and prints a table; ``--json PATH`` also writes
machine info and every measurement; ``--quick`` is the under-a-minute version (fewer K,
fewer repetitions, no torch.compile, no subprocess cases); ``--cases a,b`` picks cases.

What is measured, per case and implementation:

* compile time, split into trace + lower and XLA compile (``jax.jit(f).trace(...)``,
  ``.lower()``, ``.compile()`` on the very jit object the solver then calls, so the
  measured compile is the one the timed steps reuse); torch.compile's first call;
* step latency: median / min / max over repetitions (enough to pass a minimum count and
  a minimum time, capped by a maximum time), each step brought back to the host as
  ``u0`` only (``np.asarray(u0)`` waits for the whole computation);
* ratios: library median ÷ peer median for every peer measured at the same point in the
  same run (> 1: the library is slower). The library and the hand-fused JAX step are
  timed in alternation, call by call (:func:`time_interleaved`), so their ratio — the
  abstraction overhead — holds even on a machine whose speed drifts; the torch and NumPy
  peers are timed alone right after (their spinning OpenMP threads would slow XLA).

Cases: ``paper`` (K sweep, all peers), ``trig`` (the same with the opt-in polynomial
sin/cos, library and fused reference), ``iocp``, ``scaling_n`` and ``scaling_slots``
(with least-squares growth fits), ``feasibility``, ``shooting`` (if the optax solver
exists), ``recompile`` (every number changes each step; compilations counted),
``pcache`` (first-step latency of a fresh process with and without JAX's persistent
compilation cache, in subprocesses), and ``breakdown`` (where a step's time goes:
noise, sample costs, the library's extra nominal rollouts, Python dispatch).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib.util
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import machine
from benchmarks.cases_batch import case_batch
from benchmarks.peers import jax_fused, numbers, numpy_mppi, torch_mppi
from benchmarks.problem import (
    HORIZON,
    paper_iocp,
    paper_problem,
    varied_problem,
)
from mpcbuilder import MPPI, Penalty, check_feasibility, compiler, jit_cache
from mpcbuilder import feasibility as feasibility_module
from mpcbuilder import noise as mpcbuilder_noise
from mpcbuilder._pytree import as_float
from mpcbuilder.compiler import compiler_options
from mpcbuilder.solvers.mppi import NOISE_STD, MPPIParams

LIBRARY = "mpcbuilder"
PEERS = ("jax_fused", "numpy", "pytorch_mppi", "torch_compile")
#: Timed in alternation at each point (see :func:`time_interleaved`): the ratio that
#: measures the abstraction's cost.
INTERLEAVED = (LIBRARY, "jax_fused")
CASES = (
    "paper",
    "trig",
    "lean",
    "iocp",
    "scaling_n",
    "scaling_slots",
    "feasibility",
    "iterations",
    "batch",
    "builder",
    "shooting",
    "recompile",
    "pcache",
    "breakdown",
)
#: Cases left out of --quick unless asked for by name (subprocesses and cold caches).
SLOW_CASES = ("pcache",)


@dataclasses.dataclass(frozen=True)
class Settings:
    """How hard the suite measures; :data:`QUICK` and :data:`FULL` are the two presets."""

    quick: bool
    warmup: int
    min_reps: int
    max_reps: int
    min_time_s: float
    max_time_s: float
    ks: tuple[int, ...]
    iocp_ks: tuple[int, ...]
    scale_k: int
    ns: tuple[int, ...]
    slots: tuple[int, ...]
    breakdown_k: int
    recompile_k: int
    recompile_steps: int
    shooting_steps: int
    torch_compile_ks: tuple[int, ...]
    scaling_peers: tuple[str, ...]


QUICK = Settings(
    quick=True,
    warmup=2,
    min_reps=5,
    max_reps=300,
    min_time_s=0.15,
    max_time_s=0.6,
    ks=(1024, 4096),
    iocp_ks=(1024,),
    scale_k=1024,
    ns=(10, 20, 40),
    slots=(0, 6, 12),
    breakdown_k=1024,
    recompile_k=256,
    recompile_steps=12,
    shooting_steps=3,
    torch_compile_ks=(),
    # Compiles dominate --quick: the scaling points off the paper point run the library only.
    scaling_peers=(),
)
FULL = Settings(
    quick=False,
    warmup=5,
    min_reps=30,
    max_reps=5000,
    min_time_s=1.0,
    max_time_s=4.0,
    ks=(256, 1024, 4096, 16384),
    iocp_ks=(1024, 4096),
    scale_k=4096,
    ns=(10, 20, 40, 80),
    slots=(0, 2, 6, 12, 24),
    breakdown_k=4096,
    recompile_k=1024,
    recompile_steps=40,
    shooting_steps=10,
    torch_compile_ks=(1024, 4096, 16384),
    scaling_peers=("jax_fused",),
)


# ----- measuring ----------------------------------------------------------------------
def _warm(fn: Callable[[], Any], s: Settings) -> None:
    t0 = time.perf_counter()
    fn()
    # A slow peer (seconds per step on a loaded box) gets one warm-up call, not five.
    for _ in range(s.warmup - 1 if time.perf_counter() - t0 < 0.2 else 0):
        fn()


def _stats(times: list[float]) -> dict[str, Any]:
    ms = np.asarray(times) * 1e3
    return {
        "median_ms": float(np.median(ms)),
        "min_ms": float(ms.min()),
        "max_ms": float(ms.max()),
        "reps": len(times),
    }


def time_calls(fn: Callable[[], Any], s: Settings) -> dict[str, Any]:
    """Latency statistics of ``fn()`` (which must block until its result is on the host)."""
    return time_interleaved({"fn": fn}, s)["fn"]


def time_interleaved(fns: dict[str, Callable[[], Any]], s: Settings) -> dict[str, dict]:
    """Latency statistics of several implementations timed in alternation.

    Round robin, one call of each per round, every implementation the same number of
    calls: a shared machine's speed drifts over seconds (other tenants, clock changes),
    and alternating makes the drift hit all of them alike, so their ratios stay honest
    even when the absolute numbers move. The time budget scales with the number of
    implementations.
    """
    for fn in fns.values():
        _warm(fn, s)
    times: dict[str, list[float]] = {name: [] for name in fns}
    m = len(fns)
    start = time.perf_counter()
    reps = 0
    while True:
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
        reps += 1
        elapsed = time.perf_counter() - start
        if reps >= s.max_reps or (elapsed >= s.max_time_s * m and reps >= 3):
            break
        if reps >= s.min_reps and elapsed >= s.min_time_s * m:
            break
    return {name: _stats(t) for name, t in times.items()}


def aot_compile(jitted: Any, *args: Any, **kwargs: Any) -> tuple[Any, dict[str, float]]:
    """Trace, lower and compile ``jitted`` for ``args``, timing each stage."""
    t0 = time.perf_counter()
    traced = jitted.trace(*args, **kwargs)
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    compiled = lowered.compile()
    t3 = time.perf_counter()
    return compiled, {"trace_s": t1 - t0, "lower_s": t2 - t1, "compile_s": t3 - t2}


def _host_x0(x0: dict) -> dict:
    # What MPPI.step does to x0 before dispatch; done here too so AOT sees the same types.
    return {k: as_float(v) for k, v in x0.items()}


class LibraryRunner:
    """The library's public MPPI step on one OCP, with its compile measured AOT.

    The trace/lower/compile runs on the solver's own jitted function for this
    structure (``StructureCache.get``), so the timed ``solver.step`` calls reuse it.
    """

    name = LIBRARY

    def __init__(self, ocp, x0: dict, num_samples: int, seed: int = 0, predict: bool = True):
        self.ocp, self.x0 = ocp, x0
        self.solver = MPPI(num_samples=num_samples, predict=predict)
        self.state = self.solver.init(ocp, key=seed)
        args = (self.solver.params, ocp, self.state, _host_x0(x0))
        jitted = _solver_jit(self.solver, args)
        self.compiled, self.compile_info = aot_compile(jitted, *args)
        # The library's cache entry compiles a packed program (see StructureCache);
        # a plain jax.jit takes the arguments as they are.
        self._arguments = getattr(jitted, "arguments", lambda *a: a)

    def step(self) -> np.ndarray:
        result, self.state = self.solver.step(self.ocp, self.state, self.x0)
        return np.asarray(result.u)

    def step_aot(self) -> np.ndarray:
        """The compiled executable called directly: the step without Python dispatch."""
        args = self._arguments(self.solver.params, self.ocp, self.state, _host_x0(self.x0))
        result, self.state = self.compiled(*args)
        return np.asarray(result.u)


def _solver_jit(solver: Any, args: tuple, pure: Callable | None = None) -> Any:
    """The jitted step a library solver will call for ``args`` (its structure cache entry).

    AOT-compiling that very object makes the measured compile the one the timed steps
    reuse. A solver without the cache gets a plain ``jax.jit`` of its pure step (then
    the public step compiles once more, untimed).
    """
    cache = getattr(solver, "_step", None)
    if cache is not None and hasattr(cache, "get"):
        return cache.get(*args)
    pure = getattr(solver, "pure_step", None) or pure
    if pure is None:  # pragma: no cover - depends on the library's version
        from mpcbuilder.solvers.mppi import mppi_step as pure
    return jax.jit(pure)


@dataclasses.dataclass
class Context:
    """State shared by the cases of one run."""

    s: Settings
    peers: dict[str, dict[str, Any]]  # name -> {"available": bool, "reason": str}
    rows: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    notes: list[str] = dataclasses.field(default_factory=list)
    fits: dict[str, Any] = dataclasses.field(default_factory=dict)
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)
    memo: dict[tuple, dict[str, Any]] = dataclasses.field(default_factory=dict)
    case: str = ""
    case_index: int = 0
    case_total: int = 0
    t_start: float = dataclasses.field(default_factory=time.perf_counter)

    def progress(self, what: str) -> None:
        """One line on stderr per measurement: the long run's progress indicator."""
        el = time.perf_counter() - self.t_start
        print(
            f"[{int(el // 60):02d}:{el % 60:04.1f}] case {self.case_index}/{self.case_total} "
            f"{self.case}: {what}",
            file=sys.stderr,
            flush=True,
        )

    def use(self, peer: str) -> bool:
        return self.peers.get(peer, {}).get("available", False)


def _row(
    case: str, point: dict, impl: str, compile_info: dict | None, lat: dict | None, **extra: Any
) -> dict[str, Any]:
    ci = compile_info or {}
    trace_lower = None
    if ci.get("trace_s") is not None:
        trace_lower = ci["trace_s"] + ci["lower_s"]
    row = {
        "case": case,
        "point": point,
        "impl": impl,
        "trace_lower_s": trace_lower,
        "trace_s": ci.get("trace_s"),
        "lower_s": ci.get("lower_s"),
        "compile_s": ci.get("compile_s"),
        **(lat or {}),
    }
    row.update(extra)
    return row


def _fmt_point(point: dict) -> str:
    return " ".join(f"{k}={v}" for k, v in point.items())


def _runner(impl: str, problem: Any, k: int, predict: bool = True) -> Any:
    if impl == LIBRARY:
        return LibraryRunner(problem.ocp, problem.x0, k, predict=predict)
    if impl == "jax_fused":
        return jax_fused.Runner(numbers(problem), k)
    if impl == "numpy":
        return numpy_mppi.Runner(numbers(problem), k)
    if impl == "pytorch_mppi":
        return torch_mppi.PytorchMPPIRunner(numbers(problem), k)
    if impl == "torch_compile":
        return torch_mppi.TorchCompiledRunner(numbers(problem), k)
    raise ValueError(impl)


def memo_key(
    impl: str,
    k: int,
    n: int = HORIZON,
    slots: int = 6,
    trig: str = "xla",
    predict: bool = True,
) -> tuple:
    """The key of one measured point in ``Context.memo`` (written by :func:`measure_point`,
    read by the cases that reuse its rows)."""
    return (impl, k, n, slots, trig, predict)


def measure_point(
    ctx: Context,
    impls: tuple[str, ...],
    k: int,
    n: int = HORIZON,
    slots: int = 6,
    trig: str = "xla",
    predict: bool = True,
) -> dict[str, dict]:
    """Compile and time implementations on the paper OCP at (K, N, slots), memoised.

    The ones not measured yet are compiled first, then timed together
    (:func:`time_interleaved`), so the ratios between them come from the same seconds.
    ``trig`` is the KinematicBicycle's and ``predict`` the library MPPI's (the point names
    them when they are not the defaults).
    """
    point = {"K": k, "N": n, "slots": slots, **({"trig": trig} if trig != "xla" else {})}
    if not predict:
        point["predict"] = False
    memo = lambda impl: memo_key(impl, k, n, slots, trig, predict)  # noqa: E731
    todo = [impl for impl in impls if memo(impl) not in ctx.memo]
    runners: dict[str, Any] = {}
    problem = paper_problem(horizon=n, n_slots=slots, trig=trig)
    for impl in todo:
        ctx.progress(f"{impl} {_fmt_point(point)}")
        try:
            runner = _runner(impl, problem, k, predict)
            runner.step()  # a step that fails is reported, not timed with the others
            runners[impl] = runner
        except Exception as e:  # noqa: BLE001 - a failing implementation is a result too
            row = _row("", point, impl, None, None, error=f"{type(e).__name__}: {e}")
            ctx.progress(f"  {impl} failed: {row['error']}")
            ctx.memo[memo(impl)] = row
    # The JAX implementations alternate; torch and NumPy run alone, because their
    # OpenMP/BLAS threads keep spinning after each call and would slow XLA's next one.
    groups = [[i for i in runners if i in INTERLEAVED]]
    groups += [[i] for i in runners if i not in INTERLEAVED]
    lat: dict[str, Any] = {}
    for group in filter(None, groups):
        ctx.progress(f"timing {', '.join(group)} {_fmt_point(point)}")
        try:
            lat.update(time_interleaved({i: runners[i].step for i in group}, ctx.s))
        except Exception as e:  # noqa: BLE001
            for i in group:
                lat[i] = f"{type(e).__name__}: {e}"
    for impl, runner in runners.items():
        if isinstance(lat[impl], str):
            row = _row("", point, impl, None, None, error=lat[impl])
            ctx.progress(f"  {impl} failed: {row['error']}")
        else:
            row = _row("", point, impl, runner.compile_info, lat[impl])
        if impl == LIBRARY:
            row["_runner"] = runner  # the breakdown case reuses it; dropped from the JSON
        ctx.memo[memo(impl)] = row
    return {impl: ctx.memo[memo(impl)] for impl in impls}


def measure(ctx: Context, impl: str, k: int, n: int = HORIZON, slots: int = 6) -> dict:
    """One implementation at one point (see :func:`measure_point`)."""
    return measure_point(ctx, (impl,), k, n, slots)[impl]


def add_point(
    ctx: Context,
    peers: tuple[str, ...],
    k: int,
    n: int = HORIZON,
    slots: int = 6,
    trig: str = "xla",
    predict: bool = True,
) -> dict:
    """The library and the given peers at one point, with ratios; appends the rows."""
    chosen = tuple(
        peer
        for peer in peers
        if ctx.use(peer) and (peer != "torch_compile" or k in ctx.s.torch_compile_ks)
    )
    rows = measure_point(ctx, (LIBRARY, *chosen), k, n, slots, trig, predict)
    lib = rows[LIBRARY]
    ratios = {}
    peer_rows = []
    for peer in chosen:
        row = rows[peer]
        peer_rows.append(row)
        if "median_ms" in row and "median_ms" in lib:
            ratios[peer] = lib["median_ms"] / row["median_ms"]
    ctx.rows.append({**lib, "case": ctx.case, "ratio_to": ratios})
    for row in peer_rows:
        r = ratios.get(row["impl"])
        ctx.rows.append({**row, "case": ctx.case, "lib_over_this": r})
    return lib


# ----- the cases ----------------------------------------------------------------------
def case_paper(ctx: Context) -> None:
    """The paper's OCP, K sweep, every available peer."""
    for k in ctx.s.ks:
        add_point(ctx, PEERS, k)


def case_trig(ctx: Context) -> None:
    """The paper's OCP with the opt-in ``KinematicBicycle(trig="polynomial")``.

    Library and fused reference both compute sin/cos with :func:`mpcbuilder.trig.sincos`
    (same maths), next to the default rows of the ``paper`` case.
    """
    for k in ctx.s.ks:
        add_point(ctx, ("jax_fused",), k, trig="polynomial")


def case_lean(ctx: Context) -> None:
    """The paper's OCP with ``MPPI(predict=False)``: the step returns only what the fused
    reference returns (the input and the next solver state), without the rollout of the
    new nominal that the default result carries (its predicted trajectory and cost).
    """
    for k in ctx.s.ks:
        add_point(ctx, ("jax_fused",), k, predict=False)
        # The fused step is the paper case's program, found in JAX's in-memory cache here:
        # its compile was measured there, and this row's ~0 s would read as a result.
        fused = ctx.rows[-1]
        if fused["impl"] == "jax_fused":
            fused.update(trace_lower_s=None, trace_s=None, lower_s=None, compile_s=None)


def case_iocp(ctx: Context) -> None:
    """iOCP(LaneKeep → LaneChange), 6 vehicles: two state copies rolled out per sample."""
    for k in ctx.s.iocp_ks:
        point = {"K": k, "N": HORIZON, "slots": 6}
        ctx.progress(f"{LIBRARY} iOCP {_fmt_point(point)}")
        x0 = paper_problem().x0
        try:
            runner = LibraryRunner(paper_iocp(), x0, k)
            row = _row(
                ctx.case, point, LIBRARY, runner.compile_info, time_calls(runner.step, ctx.s)
            )
            plain = ctx.memo.get(memo_key(LIBRARY, k))
            if plain and "median_ms" in plain:
                row["over_plain_ocp"] = row["median_ms"] / plain["median_ms"]
                ctx.notes.append(
                    f"iocp K={k}: {row['over_plain_ocp']:.2f}x the plain OCP's step "
                    "(two state copies, the target's constraints as penalties)"
                )
        except Exception as e:  # noqa: BLE001
            row = _row(ctx.case, point, LIBRARY, None, None, error=f"{type(e).__name__}: {e}")
        ctx.rows.append(row)


def fit_growth(xs: list[float], ts: list[float], label: str) -> dict[str, Any]:
    """Least squares ``t = a + b x``, R², residuals, the local growth order, a verdict.

    Linear means R² ≥ 0.97 and every point within 15 % of its own value (or 5 % of the
    largest, for the small, overhead-dominated points) of the line. The local order is
    the log-log slope over the upper half of the x range (1 for linear growth once the
    fixed overhead no longer matters, 2 for quadratic), so a failed verdict says how.
    """
    x, t = np.asarray(xs, float), np.asarray(ts, float)
    if len(x) < 3:
        return {"label": label, "verdict": "too few points for a fit"}
    a_mat = np.stack([np.ones_like(x), x], axis=1)
    (a, b), *_ = np.linalg.lstsq(a_mat, t, rcond=None)
    pred = a + b * x
    ss_res = float(np.sum((t - pred) ** 2))
    ss_tot = float(np.sum((t - t.mean()) ** 2)) or 1e-30
    r2 = 1.0 - ss_res / ss_tot
    tol = np.maximum(0.15 * t, 0.05 * t.max())
    worst = float(np.max(np.abs(t - pred) / np.maximum(t, 1e-9)))
    upper = x >= np.median(x)
    pos = upper & (x > 0) & (t > 0)
    order = float(np.polyfit(np.log(x[pos]), np.log(t[pos]), 1)[0]) if pos.sum() >= 2 else None
    linear = r2 >= 0.97 and bool(np.all(np.abs(t - pred) <= tol))
    if linear:
        verdict = "linear"
    else:
        how = "superlinear" if order is not None and order > 1.2 else "irregular"
        verdict = f"NOT linear ({how}: R²={r2:.3f}, worst point {100 * worst:.0f}% off"
        verdict += f", local order {order:.2f})" if order is not None else ")"
    return {
        "label": label,
        "x": xs,
        "t_ms": ts,
        "intercept_ms": float(a),
        "slope_ms": float(b),
        "r2": r2,
        "max_rel_residual": worst,
        "local_order": order,
        "verdict": verdict,
    }


def _fit_rows(
    ctx: Context,
    key: str,
    label: str,
    xs: list[float],
    impls: tuple[str, ...],
    pick: Callable[[str], list[dict]],
) -> None:
    for impl in impls:
        rows = pick(impl)
        if len(rows) != len(xs) or any("min_ms" not in r for r in rows):
            continue
        # Fitted on the minimum: the least load-sensitive statistic on a shared machine;
        # the median fit is kept beside it.
        fit = fit_growth(xs, [r["min_ms"] for r in rows], label)
        fit["median_fit"] = fit_growth(xs, [r["median_ms"] for r in rows], label)
        ctx.fits[f"{key}/{impl}"] = fit


def case_scaling_n(ctx: Context) -> None:
    """Latency vs N at fixed K; fitted against K·N (and, for the paper case, the K sweep)."""
    k = ctx.s.scale_k
    for n in ctx.s.ns:
        add_point(ctx, ctx.s.scaling_peers if n != HORIZON else ("jax_fused",), k, n=n)
    xs = [float(k * n) for n in ctx.s.ns]
    _fit_rows(
        ctx,
        "vs_KN(N sweep)",
        "K·N",
        xs,
        (LIBRARY, "jax_fused"),
        lambda impl: [ctx.memo.get(memo_key(impl, k, n), {}) for n in ctx.s.ns],
    )
    ks = ctx.s.ks
    _fit_rows(
        ctx,
        "vs_KN(K sweep)",
        "K·N",
        [float(kk * HORIZON) for kk in ks],
        (LIBRARY, "jax_fused"),
        lambda impl: [ctx.memo.get(memo_key(impl, kk), {}) for kk in ks],
    )


def case_scaling_slots(ctx: Context) -> None:
    """Latency vs the number of vehicle slots at fixed K; fitted against slots."""
    k = ctx.s.scale_k
    for sl in ctx.s.slots:
        add_point(ctx, ctx.s.scaling_peers if sl != 6 else ("jax_fused",), k, slots=sl)
    _fit_rows(
        ctx,
        "vs_slots",
        "slots",
        [float(s) for s in ctx.s.slots],
        (LIBRARY, "jax_fused"),
        lambda impl: [ctx.memo.get(memo_key(impl, k, slots=sl), {}) for sl in ctx.s.slots],
    )


def case_feasibility(ctx: Context) -> None:
    """The MPC Switcher's feasibility check (one rollout), jitted as a user would."""
    p = paper_problem()
    prev = jnp.zeros((HORIZON, 2), jnp.float32)
    u_prev = jnp.zeros((2,), jnp.float32)
    x0 = _host_x0(p.x0)
    ctx.progress("check_feasibility")
    fn = jax.jit(check_feasibility)
    compiled, info = aot_compile(fn, p.ocp, x0, prev, u_prev)

    def run() -> np.ndarray:
        return np.asarray(compiled(p.ocp, x0, prev, u_prev).feasible)

    ctx.rows.append(
        _row(
            ctx.case,
            {"N": HORIZON, "slots": 6},
            LIBRARY,
            info,
            time_calls(run, ctx.s),
            feasible=bool(run()),
        )
    )
    # The public call as the README writes it, eagerly: compiled once per structure by
    # check_feasibility's own StructureCache, so after the first call it costs a dispatch.
    ctx.progress("check_feasibility, eager public call")
    compilations = feasibility_module.CACHE.compilations
    t0 = time.perf_counter()
    check_feasibility(p.ocp, p.x0, prev, u_prev)
    first_s = time.perf_counter() - t0

    def eager() -> bool:
        return bool(check_feasibility(p.ocp, p.x0, prev, u_prev).feasible)

    ctx.rows.append(
        _row(
            ctx.case,
            {"N": HORIZON, "slots": 6, "call": "eager"},
            LIBRARY,
            {"trace_s": None, "lower_s": None, "compile_s": first_s},
            time_calls(eager, ctx.s),
            feasible=eager(),
            compilations=feasibility_module.CACHE.compilations - compilations,
        )
    )


def case_iterations(ctx: Context) -> None:
    """``MPPI(iterations=n)``: cost reached against updates per call, and the time it takes.

    The paper's OCP from its start state at K = 1024, a fresh solver per n (so every row
    starts from the same zero warm start and the same key); one call of n updates, the
    cost of the returned nominal (``result.cost``, ``Σ C_k``) averaged over a few seeds.
    """
    p = paper_problem()
    x0 = _host_x0(p.x0)
    k = 1024
    seeds = range(4 if ctx.s.quick else 8)
    reached = []
    for n in (1, 2, 4, 8):
        ctx.progress(f"MPPI iterations={n}")
        solver = MPPI(num_samples=k, iterations=n)
        t0 = time.perf_counter()
        solver.step(p.ocp, solver.init(p.ocp, 0), x0)[0].u.block_until_ready()
        compile_s = time.perf_counter() - t0
        costs = [float(solver.step(p.ocp, solver.init(p.ocp, seed), x0)[0].cost) for seed in seeds]
        state = solver.init(p.ocp, 0)

        def run(solver=solver, state=state) -> Any:
            return solver.step(p.ocp, state, x0)[0].u.block_until_ready()

        ctx.rows.append(
            _row(
                ctx.case,
                {"K": k, "iterations": n},
                LIBRARY,
                {"trace_s": None, "lower_s": None, "compile_s": compile_s},
                time_calls(run, ctx.s),
                cost_mean=float(np.mean(costs)),
                cost_min=float(np.min(costs)),
            )
        )
        reached.append(f"{n}: {np.mean(costs):.1f} in {ctx.rows[-1]['median_ms']:.2f} ms")
    ctx.notes.append(
        f"iterations: K={k}, cost of the returned nominal (mean over {len(seeds)} seeds) "
        "and median time per call, by updates per call: " + "; ".join(reached)
    )


def case_builder(ctx: Context) -> None:
    """A full MPC Builder control step (assign, compose, check, solve, report) at K = 1024.

    The paper's scene as an :class:`~mpcbuilder.driving.Observation` (ego in lane 0, the six cars),
    driven with IDLE (lane keep: the steady state) and with LANE_RIGHT held (a request to
    change into lane 1's gap: the switcher's checks and iOCP steps, then whatever it
    decided), with the builder and highway settings of the demo and the experiment
    (:func:`mpcbuilder.driving.envs.highway_setup.highway_builder`). The observation does not move,
    so every step solves the same scene from the last warm start. The first step of each
    command compiles and is left out; ``compile_s`` is its wall time.
    """
    from mpcbuilder.driving import Command, Observation
    from mpcbuilder.driving.envs.highway_setup import highway_builder

    p = paper_problem()
    scene = p.scene
    obs = Observation(
        0.0,
        ego=np.array([p.x0[k] for k in ("x", "y", "theta", "v")], np.float64),
        vehicles=np.stack([scene.x, scene.y, scene.vx, scene.vy], axis=1),
        lane_centers=(0.0, 4.0, 8.0),
    )
    k = 1024
    for command in (Command.IDLE, Command.LANE_RIGHT):
        ctx.progress(f"MPC Builder step, {command.name}")
        builder = highway_builder(num_samples=k)
        builder.reset(obs)
        t0 = time.perf_counter()
        builder.step(obs, command)  # compiles this command's structures
        compile_s = time.perf_counter() - t0

        def run(builder=builder, command=command) -> Any:
            return builder.step(obs, command)[0]

        lat = time_calls(run, ctx.s)
        info = {"trace_s": None, "lower_s": None, "compile_s": compile_s}
        ctx.rows.append(
            _row(ctx.case, {"K": k, "command": command.name}, LIBRARY, info, lat,
                 compilations=builder.compilations)
        )  # fmt: skip


def _find_shooting() -> tuple[Any, str]:
    if importlib.util.find_spec("mpcbuilder.solvers.shooting") is None:
        return None, "mpcbuilder.solvers.shooting does not exist (yet)"
    try:
        from mpcbuilder.solvers import shooting
    except Exception as e:  # noqa: BLE001 - a half-written module must not stop the suite
        return None, f"mpcbuilder.solvers.shooting does not import: {type(e).__name__}: {e}"
    if not hasattr(shooting, "Shooting"):
        return None, "mpcbuilder.solvers.shooting has no Shooting class"
    return shooting, ""


def _plan_quality(ocp, x0: dict, nominal) -> dict[str, float]:
    """One plan scored three ways, the same for every solver."""
    from mpcbuilder.solvers.shooting import shooting_loss

    traj = ocp.rollout(x0, nominal)
    return {
        "J": float(traj.total_cost),
        "mppi_cost": float(ocp.mppi_cost(x0, nominal)),
        "penalised_loss": float(shooting_loss(ocp, x0, nominal)),
        "violated_entries": int(np.sum(np.asarray(traj.g) > 0)),
    }


def case_shooting(ctx: Context) -> None:
    """The optax shooting solver: compile, step latency, and plan quality vs MPPI at equal time."""
    mod, why = _find_shooting()
    if mod is None:
        ctx.notes.append(f"shooting: skipped: {why}")
        ctx.progress(f"skipped: {why}")
        return
    p = paper_problem()
    solver = mod.Shooting()
    iters = int(solver.params.num_iters)
    state0 = solver.init(p.ocp)
    args = (solver.params, p.ocp, state0, _host_x0(p.x0))
    ctx.progress(f"Shooting(num_iters={iters})")
    _, info = aot_compile(_solver_jit(solver, args, getattr(mod, "shooting_step", None)), *args)
    st = [state0]

    def run() -> np.ndarray:
        r, st[0] = solver.step(p.ocp, st[0], p.x0)
        return np.asarray(r.u)

    lat = time_calls(run, ctx.s)
    # Equal wall time, from the same cold start: shooting takes `steps` control steps
    # from x0; MPPI (K = 1024) takes as many steps as fit in the same time.
    steps = ctx.s.shooting_steps
    st_s = solver.init(p.ocp)
    t0 = time.perf_counter()
    for _ in range(steps):
        r, st_s = solver.step(p.ocp, st_s, p.x0)
        np.asarray(r.u)
    budget = time.perf_counter() - t0
    shoot_q = _plan_quality(p.ocp, p.x0, st_s.nominal)
    mppi = LibraryRunner(p.ocp, p.x0, 1024)
    mppi.state = mppi.solver.init(p.ocp)
    n_mppi, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < budget or n_mppi == 0:
        mppi.step()
        n_mppi += 1
    mppi_q = _plan_quality(p.ocp, p.x0, mppi.state.nominal)
    ctx.rows.append(
        _row(ctx.case, {"iters": iters, "N": HORIZON, "slots": 6}, "shooting", info, lat)
    )
    ctx.extra["shooting_vs_mppi"] = {
        "budget_s": budget,
        "shooting_steps": steps,
        "mppi_steps": n_mppi,
        "mppi_K": 1024,
        "shooting": shoot_q,
        "mppi": mppi_q,
    }
    ctx.notes.append(
        f"shooting vs MPPI at equal wall time ({budget * 1e3:.0f} ms from rest): "
        f"shooting {steps} steps J={shoot_q['J']:.1f} violated={shoot_q['violated_entries']}; "
        f"MPPI K=1024 {n_mppi} steps J={mppi_q['J']:.1f} "
        f"violated={mppi_q['violated_entries']}"
    )


def case_recompile(ctx: Context) -> None:
    """Every number changes every step; two structures alternate. Count compilations."""
    k = ctx.s.recompile_k
    solver = MPPI(num_samples=k)
    rng = np.random.default_rng(0)
    structures = (6, 2)
    state = None
    build_ms, step_ms, seen = [], [], set()
    ctx.progress(f"{ctx.s.recompile_steps} steps, K={k}, slots alternating {structures}")
    for i in range(ctx.s.recompile_steps):
        slots = structures[(i // 3) % 2]
        t0 = time.perf_counter()
        problem, x0 = varied_problem(rng, slots)
        params = MPPIParams(
            temperature=float(rng.uniform(5.0, 20.0)),
            noise_std=np.asarray(NOISE_STD, np.float32) * rng.uniform(0.8, 1.2, 2),
            penalty=Penalty(mu=float(rng.uniform(50.0, 200.0))),
            num_samples=k,
        )
        t1 = time.perf_counter()
        if state is None:
            state = solver.init(problem.ocp)
        before = solver.compilations
        result, state = solver.step(problem.ocp, state, x0, params)
        np.asarray(result.u)
        t2 = time.perf_counter()
        build_ms.append((t1 - t0) * 1e3)
        if solver.compilations == before:  # only steps that did not compile
            step_ms.append((t2 - t1) * 1e3)
        seen.add(slots)
    ok = solver.compilations == len(seen)
    ctx.extra["recompile"] = {
        "steps": ctx.s.recompile_steps,
        "structures": len(seen),
        "compilations": solver.compilations,
        "ok": ok,
        "K": k,
        "build_ocp_median_ms": float(np.median(build_ms)),
        "step_median_ms": float(np.median(step_ms)) if step_ms else None,
    }
    ctx.notes.append(
        f"recompile: {ctx.s.recompile_steps} steps with every number changed, "
        f"{len(seen)} structures -> {solver.compilations} compilations "
        f"({'OK' if ok else 'FAIL: recompiles on numbers'}); building the OCP "
        f"{np.median(build_ms):.2f} ms/step, step "
        f"{np.median(step_ms) if step_ms else float('nan'):.2f} ms"
    )
    ctx.rows.append(
        _row(
            ctx.case,
            {"K": k, "steps": ctx.s.recompile_steps},
            LIBRARY,
            None,
            {
                "median_ms": float(np.median(step_ms)) if step_ms else None,
                "min_ms": float(np.min(step_ms)) if step_ms else None,
                "max_ms": float(np.max(step_ms)) if step_ms else None,
                "reps": len(step_ms),
            },
            compilations=solver.compilations,
            structures=len(seen),
        )
    )


def child_first_step(k: int) -> None:
    """Run in a fresh process: time imports, build, and the first and second MPPI steps."""
    t_proc = time.perf_counter()
    p = paper_problem()
    solver = MPPI(num_samples=k)
    state = solver.init(p.ocp)
    t0 = time.perf_counter()
    r, state = solver.step(p.ocp, state, p.x0)
    np.asarray(r.u)
    t1 = time.perf_counter()
    r, state = solver.step(p.ocp, state, p.x0)
    np.asarray(r.u)
    t2 = time.perf_counter()
    print(json.dumps({"setup_s": t0 - t_proc, "first_step_s": t1 - t0, "second_step_s": t2 - t1}))


def case_pcache(ctx: Context) -> None:
    """First-step latency of a fresh process: no cache, cache being filled, cache warm.

    The persistent cache is JAX's own, opted into with ``JAX_COMPILATION_CACHE_DIR``
    (thresholds at zero so the small step is cached too); each run is a subprocess.
    """
    k = 1024
    runs = {}
    with tempfile.TemporaryDirectory(prefix="mpcb-jax-cache-") as cache_dir:
        for label, cache in (("no_cache", False), ("cache_cold", True), ("cache_warm", True)):
            env = dict(os.environ)
            for var in (
                "JAX_COMPILATION_CACHE_DIR",
                "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
                "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES",
            ):
                env.pop(var, None)
            if cache:
                env["JAX_COMPILATION_CACHE_DIR"] = cache_dir
                env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
                env["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"
            ctx.progress(f"fresh process, {label}")
            t0 = time.perf_counter()
            out = subprocess.run(
                [sys.executable, "-m", "benchmarks.jit_suite", "--child-first-step", str(k)],
                env=env,
                capture_output=True,
                text=True,
                timeout=600,
                check=False,
            )
            wall = time.perf_counter() - t0
            if out.returncode != 0:
                runs[label] = {"error": out.stderr.strip().splitlines()[-1:] or ["?"]}
                continue
            res = json.loads(out.stdout.strip().splitlines()[-1])
            res["process_wall_s"] = wall
            if cache:
                res["cache_files"] = sum(len(f) for _, _, f in os.walk(cache_dir))
            runs[label] = res
            ctx.rows.append(
                _row(
                    ctx.case,
                    {"K": k, "run": label, "stat": "first step of the process"},
                    LIBRARY,
                    None,
                    {"median_ms": res["first_step_s"] * 1e3, "reps": 1},
                    process_wall_s=wall,
                    second_step_ms=res["second_step_s"] * 1e3,
                )
            )
    ctx.extra["pcache"] = runs
    if all("first_step_s" in runs.get(r, {}) for r in ("no_cache", "cache_warm")):
        ctx.notes.append(
            f"pcache: first step of a fresh process {runs['no_cache']['first_step_s']:.2f} s "
            f"without the persistent cache, {runs['cache_warm']['first_step_s']:.2f} s with "
            f"a warm one (opt in: JAX_COMPILATION_CACHE_DIR=...)"
        )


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
    x0 = _host_x0(p.x0)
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
            _row(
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
            _row(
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


CASE_FUNCS: dict[str, Callable[[Context], None]] = {
    "paper": case_paper,
    "trig": case_trig,
    "lean": case_lean,
    "iocp": case_iocp,
    "scaling_n": case_scaling_n,
    "scaling_slots": case_scaling_slots,
    "feasibility": case_feasibility,
    "iterations": case_iterations,
    "batch": case_batch,
    "builder": case_builder,
    "shooting": case_shooting,
    "recompile": case_recompile,
    "pcache": case_pcache,
    "breakdown": case_breakdown,
}


# ----- output -------------------------------------------------------------------------
def _f(v: Any, unit: str = "", nd: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return f"{v:.{nd}f}{unit}"
    return str(v)


def format_table(rows: list[dict], info: dict, peers: dict, s: Settings) -> str:
    """The human-readable table (one line per implementation and point)."""
    head = (
        "case",
        "point",
        "impl",
        "trace+lower",
        "compile",
        "median",
        "min",
        "max",
        "reps",
        "lib÷impl",
    )
    lines = []
    body = []
    for r in rows:
        ratio = r.get("lib_over_this")
        point = _fmt_point(r["point"])
        if "error" in r:
            body.append((r["case"], point, r["impl"], "ERROR", r["error"][:60], "", "", "", "", ""))
            continue
        body.append(
            (
                r["case"],
                point,
                r["impl"],
                _f(r.get("trace_lower_s"), " s"),
                _f(r.get("compile_s"), " s"),
                _f(r.get("median_ms"), " ms", 3),
                _f(r.get("min_ms"), " ms", 3),
                _f(r.get("max_ms"), " ms", 3),
                _f(r.get("reps")),
                _f(ratio, "×") if ratio is not None else "",
            )
        )
    widths = [max(len(str(x)) for x in col) for col in zip(head, *body, strict=False)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines.append(f"machine: {machine.summary(info)}")
    lines.append(
        f"mode: {'quick' if s.quick else 'full'}; lib÷impl > 1 means the library is slower"
    )
    missing = [f"{k} ({v['reason']})" for k, v in peers.items() if not v["available"]]
    if missing:
        lines.append("peers skipped: " + "; ".join(missing))
    lines.append(fmt.format(*head))
    lines.append(fmt.format(*("-" * w for w in widths)))
    prev_case = None
    for b in body:
        if prev_case is not None and b[0] != prev_case:
            lines.append("")
        prev_case = b[0]
        lines.append(fmt.format(*b))
    return "\n".join(lines)


def format_fits(fits: dict) -> list[str]:
    out = []
    for name, f in fits.items():
        if "slope_ms" not in f:
            out.append(f"fit {name}: {f['verdict']}")
            continue
        unit = "per sample-step" if f["label"] == "K·N" else "per slot"
        per = f["slope_ms"] * 1e6 if f["label"] == "K·N" else f["slope_ms"] * 1e3
        per_unit = "ns" if f["label"] == "K·N" else "µs"
        out.append(
            f"fit {name}: t = {f['intercept_ms']:.3f} ms + {per:.2f} {per_unit} {unit} "
            f"(R²={f['r2']:.3f}, on min latency) -> {f['verdict']}; "
            f"median fit: {f['median_fit']['verdict']}"
        )
    return out


def _jsonable(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]


def peer_status(selected: tuple[str, ...], s: Settings) -> dict[str, dict[str, Any]]:
    """Which peers run in this session, and why the others do not."""
    out: dict[str, dict[str, Any]] = {}
    for name in PEERS:
        ok, why = True, ""
        if name not in selected:
            ok, why = False, "not selected (--peers)"
        elif name == "pytorch_mppi":
            ok, why = torch_mppi.pytorch_mppi_available()
        elif name == "torch_compile":
            ok, why = torch_mppi.available()
            if ok and not s.torch_compile_ks:
                ok, why = False, "off in --quick (cold compile ~15 s per K); run the full suite"
        out[name] = {"available": ok, "reason": why}
    return out


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run the selected cases; print the table; return (and maybe write) the JSON."""
    s = QUICK if args.quick else FULL
    if args.torch_compile_ks is not None:
        ks = tuple(int(x) for x in args.torch_compile_ks.split(",") if x)
        s = dataclasses.replace(s, torch_compile_ks=ks)
    if args.torch_threads and torch_mppi.torch is not None:
        torch_mppi.torch.set_num_threads(args.torch_threads)
    if args.cases:
        cases = tuple(c.strip() for c in args.cases.split(",") if c.strip())
        unknown = [c for c in cases if c not in CASE_FUNCS]
        if unknown:
            raise SystemExit(f"unknown cases {unknown}; choose from {list(CASE_FUNCS)}")
    else:
        cases = tuple(c for c in CASES if not (s.quick and c in SLOW_CASES))
    selected = tuple(args.peers.split(",")) if args.peers else PEERS
    if args.xla_defaults:
        compiler.CPU_OPTIONS.clear()
    if args.no_packing:
        jit_cache.PACK_MAX = -1
    info = machine.machine_info()
    info["library_xla_options"] = compiler.compiler_options()
    info["library_packing"] = f"leaves of up to {jit_cache.PACK_MAX} elements"
    if jit_cache.PACK_MAX < 0:
        info["library_packing"] = "off (one transfer per leaf)"
    peers = peer_status(selected, s)
    ctx = Context(s=s, peers=peers, case_total=len(cases))
    inductor_dir = None
    if peers["torch_compile"]["available"] and "TORCHINDUCTOR_CACHE_DIR" not in os.environ:
        # A fresh inductor cache, so torch.compile's compile time is the cold one a new
        # user sees, not a hit in the on-disk cache of an earlier run.
        inductor_dir = tempfile.mkdtemp(prefix="mpcb-inductor-")
        os.environ["TORCHINDUCTOR_CACHE_DIR"] = inductor_dir
        info["torch_inductor_cache"] = "fresh (cold compile)"
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    errors = {}

    def payload() -> dict[str, Any]:
        return {
            "suite": "mpcbuilder jit benchmark suite",
            "command": " ".join(
                [os.path.basename(sys.executable), "-m", "benchmarks", *sys.argv[1:]]
            ),
            "mode": "quick" if s.quick else "full",
            "started": started,
            "wall_s": time.perf_counter() - ctx.t_start,
            "machine": info,
            "load_average_end": machine.load_average(),
            "settings": dataclasses.asdict(s),
            "peers": peers,
            "cases_run": list(cases),
            "case_errors": errors,
            "rows": _jsonable(ctx.rows),
            "fits": ctx.fits,
            "extra": ctx.extra,
            "notes": ctx.notes,
        }

    for i, name in enumerate(cases, 1):
        ctx.case, ctx.case_index = name, i
        try:
            CASE_FUNCS[name](ctx)
        except Exception as e:  # noqa: BLE001 - one broken case must not lose the others
            errors[name] = f"{type(e).__name__}: {e}"
            ctx.notes.append(f"{name}: ERROR {errors[name]}")
            traceback.print_exc(file=sys.stderr)
        if args.json:  # written after every case, so an interrupted run keeps its results
            _write_json(args.json, payload())
    if inductor_dir is not None:
        shutil.rmtree(inductor_dir, ignore_errors=True)
        os.environ.pop("TORCHINDUCTOR_CACHE_DIR", None)
    result = payload()
    print(format_table(ctx.rows, info, peers, s))
    for line in format_fits(ctx.fits) + ctx.notes:
        print(line)
    print(f"total {result['wall_s']:.1f} s; load average at end {result['load_average_end']}")
    if args.json:
        _write_json(args.json, result)
        print(f"wrote {args.json}")
    return result


def _write_json(path: str, data: dict) -> None:
    tmp = f"{path}.tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=1, default=str)
    os.replace(tmp, path)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="under a minute on 2 cores")
    ap.add_argument("--json", metavar="PATH", help="write machine info and every row here")
    ap.add_argument("--cases", help=f"comma-separated subset of {','.join(CASES)}")
    ap.add_argument("--peers", help=f"comma-separated subset of {','.join(PEERS)}")
    ap.add_argument(
        "--torch-threads",
        type=int,
        default=None,
        help="torch.set_num_threads (default: torch's own choice)",
    )
    ap.add_argument(
        "--torch-compile-ks",
        default=None,
        help="K values for the torch.compile peer (e.g. 1024,4096); '' for none",
    )
    ap.add_argument(
        "--xla-flags",
        default=None,
        help="XLA_FLAGS for this run, applied before JAX starts (python -m benchmarks only); "
        "write --xla-flags=--xla_cpu_...",
    )
    ap.add_argument(
        "--cpus",
        default="all",
        metavar="LIST",
        help="pin the run to these cores before JAX starts, e.g. 0 (python -m benchmarks "
        "only; XLA:CPU then uses one thread per pinned core, see mpcbuilder.runtime)",
    )
    ap.add_argument(
        "--small-loop-bytes",
        default="auto",
        metavar="N",
        help="XLA:CPU compiles while loops touching fewer bytes than N as one kernel "
        "(python -m benchmarks only; see mpcbuilder.use_small_loop_kernels): 'auto' "
        "(default: every loop on one core, 64 KiB on more), a number, 'off', or 'keep' "
        "(leave XLA_FLAGS alone)",
    )
    ap.add_argument(
        "--xla-defaults",
        action="store_true",
        help="compile the library's steps and the fused reference with XLA's default options "
        "(mpcbuilder.compiler.CPU_OPTIONS emptied), to see what those options buy",
    )
    ap.add_argument(
        "--no-packing",
        action="store_true",
        help="the library's steps take every leaf as an argument of its own instead of "
        "packed into one buffer per dtype (mpcbuilder.jit_cache.Packing), to see what "
        "packing buys",
    )
    ap.add_argument("--child-first-step", type=int, default=None, help=argparse.SUPPRESS)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.child_first_step is not None:
        child_first_step(args.child_first_step)
        return 0
    run(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
