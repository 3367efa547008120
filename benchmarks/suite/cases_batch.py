"""The ``batch`` case of the jit suite: B problems in one batched call against B calls.

Registered with the other cases in :mod:`benchmarks.suite.registry`.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from benchmarks.suite.harness import Context, make_row
from benchmarks.suite.settings import LIBRARY
from benchmarks.suite.timing import time_interleaved

#: Problems per batch and MPPI samples per problem.
BATCH, SAMPLES = 64, 1024


def case_batch(ctx: Context) -> None:
    """B = 64 problems of the paper's OCP, K = 1024: one batched call against 64 calls.

    Every problem is :func:`benchmarks.problem.varied_problem` (the paper's OCP and scene
    with every number redrawn: start, traffic, gap, references, weights), so the 64 share
    one structure. ``batched`` is one :class:`mpcbuilder.solvers.batch.BatchSolver` step
    of all 64, brought back to the host as the ``(64, 2)`` inputs; ``sequential`` is 64
    ``MPPI.step`` calls on the same problems, all dispatched before the inputs are read
    (JAX's asynchronous dispatch is the sequential loop's best case). The two are timed
    in alternation (``time_interleaved``); ``compile_s`` is the first call's wall time
    (the batched program, and the single-problem step for the sequential loop).
    ``per_problem_ms`` is the median divided by B; the batched row's ``speedup`` is
    sequential median ÷ batched median, and ``compilations`` must stay 1 each.
    """
    from benchmarks.problem import varied_problem
    from mpcbuilder import MPPI
    from mpcbuilder.solvers.batch import BatchSolver, stack

    b, k = BATCH, SAMPLES
    rng = np.random.default_rng(0)
    pairs = [varied_problem(rng) for _ in range(b)]
    ocps = [problem.ocp for problem, _ in pairs]
    x0s = [x0 for _, x0 in pairs]
    solver = MPPI(num_samples=k)
    batch = BatchSolver(solver)
    stacked = stack(ocps)
    box: dict[str, Any] = {
        "batch": batch.init(stacked),
        "single": [solver.init(ocp, i) for i, ocp in enumerate(ocps)],
    }

    def batched() -> np.ndarray:
        results, box["batch"] = batch.step(stacked, box["batch"], x0s)
        return np.asarray(results.u)

    def sequential() -> np.ndarray:
        us = []
        for i, (ocp, x0) in enumerate(zip(ocps, x0s, strict=True)):
            result, box["single"][i] = solver.step(ocp, box["single"][i], x0)
            us.append(result.u)
        return np.stack([np.asarray(u) for u in us])

    compile_s = {}
    for name, fn in (("batched", batched), ("sequential", sequential)):
        ctx.progress(f"compile {name} B={b} K={k}")
        t0 = time.perf_counter()
        fn()
        compile_s[name] = time.perf_counter() - t0
    ctx.progress(f"timing batched, sequential B={b} K={k}")
    lat = time_interleaved({"batched": batched, "sequential": sequential}, ctx.s)
    speedup = lat["sequential"]["median_ms"] / lat["batched"]["median_ms"]
    compilations = {"batched": batch.compilations, "sequential": solver.compilations}
    for name in ("batched", "sequential"):
        info = {"trace_s": None, "lower_s": None, "compile_s": compile_s[name]}
        extra = {"speedup": speedup} if name == "batched" else {}
        ctx.rows.append(
            make_row(
                ctx.case,
                {"B": b, "K": k, "calls": 1 if name == "batched" else b},
                f"{LIBRARY} {name}",
                info,
                lat[name],
                per_problem_ms=lat[name]["median_ms"] / b,
                compilations=compilations[name],
                **extra,
            )
        )
    ctx.notes.append(
        f"batch: B={b} K={k}: one batched call {lat['batched']['median_ms']:.1f} ms, "
        f"{b} calls {lat['sequential']['median_ms']:.1f} ms ({speedup:.2f}x); "
        f"compilations {compilations}"
    )
