"""The ``shooting`` case: the optax solver's compile, latency and plan quality against MPPI."""

from __future__ import annotations

import importlib.util
import time
from typing import Any

import numpy as np

from benchmarks.problem import HORIZON, paper_problem
from benchmarks.suite.harness import Context, LibraryRunner, host_x0, make_row, solver_jit
from benchmarks.suite.timing import aot_compile, time_calls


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
    args = (solver.params, p.ocp, state0, host_x0(p.x0))
    ctx.progress(f"Shooting(num_iters={iters})")
    _, info = aot_compile(solver_jit(solver, args, getattr(mod, "shooting_step", None)), *args)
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
        make_row(ctx.case, {"iters": iters, "N": HORIZON, "slots": 6}, "shooting", info, lat)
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
