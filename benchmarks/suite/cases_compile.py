"""The compilation cases: numbers that change every step, and a fresh process's first step.

``recompile`` counts compilations while every number changes; ``pcache`` runs
:func:`child_first_step` in subprocesses (``python -m benchmarks.jit_suite
--child-first-step K``) with and without JAX's persistent compilation cache.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from benchmarks.problem import paper_problem, varied_problem
from benchmarks.suite.harness import Context, make_row
from benchmarks.suite.settings import LIBRARY
from mpcbuilder import MPPI, Penalty
from mpcbuilder.solvers.mppi import NOISE_STD, MPPIParams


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
        make_row(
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
                make_row(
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
