"""Episodes per core-hour: the in-graph engine against the highway-env loop, side by side.

    python -m benchmarks.closed_loop_rate                    # B = 1, 8, 32; 200 steps
    python -m benchmarks.closed_loop_rate --batches 30 --steps 1000 --host-episodes 2

Runs, on this machine and in one process: LVLM-MPCBuilder episodes of the highway-env loop
(:func:`run_episode`, the builder's per-structure compiled steps warmed up first), and
batches of B episodes of the in-graph loop (:mod:`mpcbuilder.driving.closed_loop`) with
each solve schedule, compilation timed apart. Prints seconds per episode-step, episodes
per core-hour (the process's cores: both engines use all of them) and the ratio to the
highway-env loop, plus the in-graph program's records per episode (the memory an episode
keeps on the device). Nothing is asserted: the numbers are this machine's.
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
from planner.hurried import HurriedDriverPlanner
from planner.hurried_jax import graph_planner


def host_rate(seeds: list[int], steps: int) -> dict:
    """The highway-env loop: wall per step, and the controller's share."""
    builder = highway_builder()
    adapter = HighwayAdapter(HighwayConfig())
    builder.warmup(adapter.reset(seeds[0]))
    walls, n, ctrl = 0.0, 0, 0.0
    for seed in seeds:
        log = run_episode(
            adapter, HurriedDriverPlanner(), builder, LoopConfig(max_steps=steps), seed
        )
        walls += log.wall_s
        n += len(log.u)
        ctrl += float(np.sum(log.latency_s))
    adapter.close()
    return {"s_per_step": walls / n, "controller_s_per_step": ctrl / n, "steps": n}


def graph_rate(seeds: list[int], steps: int, schedule: str, chunk: int) -> dict:
    """One batch of ``len(seeds)`` in-graph episodes: compile, then a timed run."""
    config = HighwayConfig()
    settings = dataclasses.replace(loop_settings(config, "mpcbuilder"), n_steps=steps)
    ctrl = controller(highway_builder())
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
    ap.add_argument("--chunk", type=int, default=8)
    args = ap.parse_args(argv)
    cores = default_workers()
    per_episode = 1000  # a 50 s episode
    host = host_rate(list(range(100, 100 + args.host_episodes)), args.steps)
    host_eph = 3600.0 / (host["s_per_step"] * per_episode * cores)
    rows = [{"engine": "highway-env", "B": 1, **host, "episodes_per_core_hour": host_eph}]
    for schedule in args.schedules:
        for b in args.batches:
            g = graph_rate(list(range(100, 100 + b)), args.steps, schedule, args.chunk)
            eph = 3600.0 / (g["s_per_step"] * per_episode * cores)
            rows.append(
                {
                    "engine": f"jax/{schedule}",
                    "B": b,
                    **g,
                    "episodes_per_core_hour": eph,
                    "x_highway_env": eph / host_eph,
                }
            )
    print(f"machine: {cores} cores; jax {jax.__version__}; {args.steps} steps per episode run")
    head = "| engine | B | ms per episode-step | episodes per core-hour (50 s) | × highway-env |"
    print(head + " compile [s] | records [kB per 50 s episode] | scratch [MB/episode] |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    nan = float("nan")
    for r in rows:
        print(
            f"| {r['engine']} | {r['B']} | {1e3 * r['s_per_step']:.2f} | "
            f"{r['episodes_per_core_hour']:.0f} | {r.get('x_highway_env', 1.0):.1f} | "
            f"{r.get('compile_s', float('nan')):.1f} | "
            f"{r.get('record_bytes_per_episode', nan) * per_episode / args.steps / 1e3:.0f} | "
            f"{r.get('scratch_bytes_per_episode', float('nan')) / 1e6:.1f} |"
        )
    print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
