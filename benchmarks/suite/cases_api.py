"""The cases of the library's other entry points: feasibility, MPPI iterations, a builder step."""

from __future__ import annotations

import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.problem import HORIZON, paper_problem
from benchmarks.suite.harness import Context, host_x0, make_row
from benchmarks.suite.settings import LIBRARY
from benchmarks.suite.timing import aot_compile, time_calls
from mpcbuilder import MPPI, check_feasibility
from mpcbuilder import feasibility as feasibility_module


def case_feasibility(ctx: Context) -> None:
    """The MPC Switcher's feasibility check (one rollout), jitted as a user would."""
    p = paper_problem()
    prev = jnp.zeros((HORIZON, 2), jnp.float32)
    u_prev = jnp.zeros((2,), jnp.float32)
    x0 = host_x0(p.x0)
    ctx.progress("check_feasibility")
    fn = jax.jit(check_feasibility)
    compiled, info = aot_compile(fn, p.ocp, x0, prev, u_prev)

    def run() -> np.ndarray:
        return np.asarray(compiled(p.ocp, x0, prev, u_prev).feasible)

    ctx.rows.append(
        make_row(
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
        make_row(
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
    x0 = host_x0(p.x0)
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
            make_row(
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
            make_row(ctx.case, {"K": k, "command": command.name}, LIBRARY, info, lat,
                 compilations=builder.compilations)
        )  # fmt: skip
