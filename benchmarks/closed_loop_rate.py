"""Episodes per core-hour: the in-graph engine against the highway-env loop, side by side.

    python -m benchmarks.closed_loop_rate                    # B = 1, 8, 32; 200 steps
    python -m benchmarks.closed_loop_rate --batches 30 --steps 1000 --host-episodes 2
    python -m benchmarks.closed_loop_rate --batches 32 --schedules gather --trig xla polynomial
    python -m benchmarks.closed_loop_rate --batches 32 --schedules gather --chunk 1 8 --cpus first

Runs, on this machine and in one process: LVLM-MPCBuilder episodes of the highway-env loop
(:func:`run_episode`, the builder's per-structure compiled steps warmed up first, the seeds
run once untimed so that no compilation falls into the timed pass), and batches of B
episodes of the in-graph loop (:mod:`mpcbuilder.driving.closed_loop`) with each solve
schedule, compilation timed apart. Prints seconds per episode-step, episodes per core-hour
(the process's cores, ``--cpus``: both engines use all of them; ``--cpus first`` is one
core, as each pinned worker of the experiment runs) and the ratio to today's highway-env
loop (XLA's sin/cos) and to the same controller on highway-env (``--trig``), plus the
in-graph program's records per episode (the memory an episode keeps on the device).
Nothing is asserted: the numbers are this machine's.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.experiment.jax_engine import spawn_scenes
from benchmarks.experiment.settings import default_workers
from mpcbuilder.driving.closed_loop import controller, loop_settings, run_episodes
from mpcbuilder.driving.envs import HighwayAdapter, HighwayConfig
from mpcbuilder.driving.envs.episode import LoopConfig, run_episode
from mpcbuilder.driving.envs.highway_setup import highway_builder
from mpcbuilder.runtime import use_cpus
from mpcbuilder.trig import METHODS
from planner.hurried import HurriedDriverPlanner
from planner.hurried_jax import graph_planner


def host_rate(seeds: list[int], steps: int, trig: str = "xla") -> dict:
    """The highway-env loop: wall per step, and the controller's share, in steady state.

    The seeds run twice: the first pass compiles every control-step structure they meet
    (``warmup`` compiles the common ones; an episode may meet more, e.g. an abort test, and
    a compilation inside a 200-step episode is most of its time), the second is timed, as
    the in-graph program's run is timed apart from its compilation.
    """
    builder = highway_builder(trig=trig)
    adapter = HighwayAdapter(HighwayConfig())
    builder.warmup(adapter.reset(seeds[0]))

    def run(seed: int):
        return run_episode(
            adapter, HurriedDriverPlanner(), builder, LoopConfig(max_steps=steps), seed
        )

    first = [run(seed) for seed in seeds]
    logs = [run(seed) for seed in seeds]
    adapter.close()
    n = sum(len(log.u) for log in logs)
    return {
        "s_per_step": sum(log.wall_s for log in logs) / n,
        "controller_s_per_step": sum(float(np.sum(log.latency_s)) for log in logs) / n,
        "first_pass_s_per_step": sum(log.wall_s for log in first) / n,
        "steps": n,
    }


def graph_rate(
    seeds: list[int], steps: int, schedule: str, chunk: int | None, trig: str = "xla"
) -> dict:
    """One batch of ``len(seeds)`` in-graph episodes: compile, then a timed run."""
    config = HighwayConfig()
    settings = dataclasses.replace(loop_settings(config, "mpcbuilder"), n_steps=steps)
    ctrl = controller(highway_builder(trig=trig))
    planner = graph_planner(HurriedDriverPlanner())
    scenes, road = spawn_scenes(config, seeds)
    run = jax.jit(run_episodes, static_argnames=("schedule", "chunk"))
    args = (settings, planner, ctrl, road, scenes, jnp.asarray(seeds))
    t0 = time.perf_counter()
    compiled = run.lower(*args, schedule=schedule, chunk=chunk).compile()
    compile_s = time.perf_counter() - t0
    try:  # XLA's buffer assignment: the program's scratch memory, all episodes together
        temp = compiled.memory_analysis().temp_size_in_bytes / len(seeds)
    except Exception:  # noqa: BLE001 - not every backend reports it
        temp = float("nan")
    t0 = time.perf_counter()
    out = jax.block_until_ready(compiled(*args))
    wall = time.perf_counter() - t0
    alive = int(np.asarray(out[1].alive).sum())
    record_bytes = sum(x.nbytes for x in jax.tree.leaves(out[1])) / len(seeds)
    return {
        "compile_s": compile_s,
        "s_per_step": wall / alive,
        "steps": alive,
        "record_bytes_per_episode": record_bytes,
        "scratch_bytes_per_episode": temp,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8, 32])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--host-episodes", type=int, default=2)
    ap.add_argument("--schedules", nargs="+", default=["gather", "select"])
    ap.add_argument(
        "--chunk",
        type=int,
        nargs="+",
        default=[None],
        help="the gather schedule's iOCP episodes per solve, each measured (default: the "
        "library's, run_episodes(chunk=None))",
    )
    ap.add_argument(
        "--trig",
        nargs="+",
        default=["xla"],
        choices=METHODS,
        help="the ego bicycle's sin/cos, each measured on both engines (KinematicBicycle.trig)",
    )
    ap.add_argument(
        "--cpus",
        default="all",
        help="cores for this process, as mpcbuilder.runtime.use_cpus reads them: 'all' "
        "(default), or 'first' for one core, as each of the experiment's pinned workers runs",
    )
    args = ap.parse_args(argv)
    use_cpus(args.cpus)  # before the first JAX computation: XLA sizes its pool then
    cores = default_workers()
    per_episode = 1000  # a 50 s episode

    def per_core_hour(s_per_step: float) -> float:
        return 3600.0 / (s_per_step * per_episode * cores)

    host_seeds = list(range(100, 100 + args.host_episodes))
    # Today's loop (XLA's sin/cos) is the reference of every ratio; a loop with another
    # trig is measured too, so that each program is also compared with its own controller.
    hosts = {t: host_rate(host_seeds, args.steps, t) for t in dict.fromkeys(["xla", *args.trig])}
    today = per_core_hour(hosts["xla"]["s_per_step"])
    rows = []
    for trig, host in hosts.items():
        eph = per_core_hour(host["s_per_step"])
        rows.append(
            {
                "engine": "highway-env",
                "trig": trig,
                "B": 1,
                **host,
                "episodes_per_core_hour": eph,
                "x_highway_env": eph / today,
                "x_same_trig": 1.0,
            }
        )
    graphs = [
        (trig, schedule, b, chunk)
        for trig in args.trig
        for schedule in args.schedules
        for b in args.batches
        for chunk in (args.chunk if schedule == "gather" else [None])
    ]
    for trig, schedule, b, chunk in graphs:
        seeds = list(range(100, 100 + b))
        g = graph_rate(seeds, args.steps, schedule, chunk, trig)
        eph = per_core_hour(g["s_per_step"])
        rows.append(
            {
                "engine": f"jax/{schedule}" + (f", chunk {chunk}" if chunk is not None else ""),
                "trig": trig,
                "B": b,
                **g,
                "episodes_per_core_hour": eph,
                "x_highway_env": eph / today,
                "x_same_trig": eph / per_core_hour(hosts[trig]["s_per_step"]),
            }
        )
    print(f"machine: {cores} cores; jax {jax.__version__}; {args.steps} steps per episode run")
    head = "| engine | trig | B | ms per episode-step | episodes per core-hour (50 s) |"
    head += " × today's highway-env loop | × highway-env, same trig |"
    print(head + " compile [s] | records [kB per 50 s episode] | scratch [MB/episode] |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    nan = float("nan")
    for r in rows:
        print(
            f"| {r['engine']} | {r['trig']} | {r['B']} | {1e3 * r['s_per_step']:.2f} | "
            f"{r['episodes_per_core_hour']:.0f} | {r['x_highway_env']:.1f} | "
            f"{r['x_same_trig']:.1f} | {r.get('compile_s', nan):.1f} | "
            f"{r.get('record_bytes_per_episode', nan) * per_episode / args.steps / 1e3:.0f} | "
            f"{r.get('scratch_bytes_per_episode', nan) / 1e6:.1f} |"
        )
    print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
