"""What one structure for every highway task costs: the MPPI step with ``OneOf`` options
against today's per-structure step (issue #16: episodes of one batch are in different tasks).

Today the builder compiles one structure per task (lane keep or lane change, constant
speed or ACC) and steps the one the task names. A batch of episodes in different tasks
needs one structure for all: ``KinematicBicycle ⊕ OneOf(LaneKeep, LaneChange) ⊕
OneOf(ConstantSpeed, AdaptiveCruise) ⊕ SurroundingVehicles``, the task a traced index.
Both are timed here on the paper's problem (:mod:`benchmarks.problem`, N = 20, six cars),
interleaved round by round so that a shared machine's load hits both alike; the report
is the median per step and the ratio.

Run ``python -m benchmarks.one_of_step`` (``--samples``, ``--rounds``, ``--cpus``; one core
by default, as the suite's ``--cpus 0``).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np


def structures(problem):
    """``(per-structure OCP, the same task as one OneOf structure)`` for the paper's problem."""
    from mpcbuilder import OCP, OneOf
    from mpcbuilder.primitives import AdaptiveCruise, LaneKeep

    ocp = problem.ocp
    bicycle, lane_change, speed, vehicles = ocp.model.members
    lateral = OneOf((LaneKeep(y_ref=0.0), lane_change), index=1, name="lateral")
    lead = AdaptiveCruise(x_lead=12.0, v_lead=22.0, brake_decel=4.0)
    longitudinal = OneOf((speed, lead), index=0, name="longitudinal")
    model = bicycle + lateral + longitudinal + vehicles
    one = OCP(model, u_min=ocp.u_min, u_max=ocp.u_max, dt=ocp.dt, horizon=ocp.horizon)
    return ocp, one


def time_steps(samples: int, rounds: int, steps: int) -> dict[str, list[float]]:
    """Median-ready per-step times [ms] of both structures, ``rounds`` interleaved rounds."""
    from benchmarks.problem import paper_problem
    from mpcbuilder import MPPI

    problem = paper_problem()
    ocps = dict(zip(("per_structure", "one_of"), structures(problem), strict=True))
    solver = MPPI(num_samples=samples)
    states = {k: solver.init(o, key=0) for k, o in ocps.items()}
    for k, o in ocps.items():  # compile, then warm
        for _ in range(3):
            res, states[k] = solver.step(o, states[k], problem.x0)
        res.u.block_until_ready()
    out: dict[str, list[float]] = {k: [] for k in ocps}
    for _ in range(rounds):
        for k, o in ocps.items():
            t0 = time.perf_counter()
            for _ in range(steps):
                res, states[k] = solver.step(o, states[k], problem.x0)
            res.u.block_until_ready()
            out[k].append((time.perf_counter() - t0) / steps * 1e3)
    return out


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, nargs="*", default=[1024, 4096])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--steps", type=int, default=50, help="steps per round")
    ap.add_argument("--cpus", default="0", help="cores to run on, as use_cpus reads (default 0)")
    args = ap.parse_args(argv)
    from mpcbuilder.runtime import use_cpus

    cores = use_cpus(args.cpus)
    from benchmarks.machine import machine_info

    info = machine_info()
    print(
        f"machine: {info['cpu_model']}, on cores {list(cores)} of {info['cores_logical']}, "
        f"load average {info['load_average']}"
    )
    print("| K | per-structure step [ms] | OneOf structure [ms] | ratio |")
    print("|---:|---:|---:|---:|")
    for k in args.samples:
        t = time_steps(k, args.rounds, args.steps)
        a, b = np.median(t["per_structure"]), np.median(t["one_of"])
        print(f"| {k} | {a:.3f} | {b:.3f} | {b / a:.2f}× |")


if __name__ == "__main__":
    main()
