"""One measured point: the run's :class:`Context`, its rows, the runners, the memo.

Every case appends rows made by :func:`make_row` to the :class:`Context` it is given;
:func:`measure_point` compiles and times implementations on the paper's OCP at one
point (memoised, so cases share points) and :func:`add_point` adds their rows with the
library-over-peer ratios.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from benchmarks.peers import jax_fused, numbers, numpy_mppi, torch_mppi
from benchmarks.problem import HORIZON, paper_problem
from benchmarks.suite.settings import INTERLEAVED, LIBRARY, Settings
from benchmarks.suite.timing import aot_compile, time_interleaved
from mpcbuilder import MPPI
from mpcbuilder._pytree import as_float


def host_x0(x0: dict) -> dict:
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
        args = (self.solver.params, ocp, self.state, host_x0(x0))
        jitted = solver_jit(self.solver, args)
        self.compiled, self.compile_info = aot_compile(jitted, *args)
        # The library's cache entry compiles a packed program (see StructureCache);
        # a plain jax.jit takes the arguments as they are.
        self._arguments = getattr(jitted, "arguments", lambda *a: a)

    def step(self) -> np.ndarray:
        result, self.state = self.solver.step(self.ocp, self.state, self.x0)
        return np.asarray(result.u)

    def step_aot(self) -> np.ndarray:
        """The compiled executable called directly: the step without Python dispatch."""
        args = self._arguments(self.solver.params, self.ocp, self.state, host_x0(self.x0))
        result, self.state = self.compiled(*args)
        return np.asarray(result.u)


def solver_jit(solver: Any, args: tuple, pure: Callable | None = None) -> Any:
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


def make_row(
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


def fmt_point(point: dict) -> str:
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
        ctx.progress(f"{impl} {fmt_point(point)}")
        try:
            runner = _runner(impl, problem, k, predict)
            runner.step()  # a step that fails is reported, not timed with the others
            runners[impl] = runner
        except Exception as e:  # noqa: BLE001 - a failing implementation is a result too
            row = make_row("", point, impl, None, None, error=f"{type(e).__name__}: {e}")
            ctx.progress(f"  {impl} failed: {row['error']}")
            ctx.memo[memo(impl)] = row
    # The JAX implementations alternate; torch and NumPy run alone, because their
    # OpenMP/BLAS threads keep spinning after each call and would slow XLA's next one.
    groups = [[i for i in runners if i in INTERLEAVED]]
    groups += [[i] for i in runners if i not in INTERLEAVED]
    lat: dict[str, Any] = {}
    for group in filter(None, groups):
        ctx.progress(f"timing {', '.join(group)} {fmt_point(point)}")
        try:
            lat.update(time_interleaved({i: runners[i].step for i in group}, ctx.s))
        except Exception as e:  # noqa: BLE001
            for i in group:
                lat[i] = f"{type(e).__name__}: {e}"
    for impl, runner in runners.items():
        if isinstance(lat[impl], str):
            row = make_row("", point, impl, None, None, error=lat[impl])
            ctx.progress(f"  {impl} failed: {row['error']}")
        else:
            row = make_row("", point, impl, runner.compile_info, lat[impl])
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
