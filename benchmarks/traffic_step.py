"""The JAX port of highway-env's traffic: its cost per scene-step, and its equivalence.

``python -m benchmarks.traffic_step`` measures microseconds per scene-step of
:func:`mpcbuilder.driving.traffic.rollout` (``jit`` of a ``vmap`` over B scenes, a
``lax.scan`` over ``--frames`` frames, ``block_until_ready``, the best of ``--repeats``
after a warm-up call) at each ``--batch`` size, next to highway-env's ``env.step`` on the
project's scenario (one frame per step at 20 Hz) on the same machine, and prints them with
the machine's CPU count and load.

``python -m benchmarks.traffic_step --equivalence`` drives the project's scenes (``--seeds``)
for ``--seconds`` both in highway-env and in the port (float64 and float32), the ego by the
equivalence test's action sequence, and prints the largest errors and the events (lane
changes, aborts, crashes) and whether they fell on the same frames.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def _jax_us_per_scene_step(batch: int, frames: int, repeats: int, partners: int | None) -> float:
    import jax
    import jax.numpy as jnp

    from mpcbuilder.driving import traffic as T

    scenes = jax.vmap(T.random_scene)(jax.random.split(jax.random.key(0), batch))
    road = T.make_road()
    u = jnp.zeros((frames, 2))
    run = jax.jit(
        jax.vmap(lambda s, r, a: T.rollout(s, r, a, partners=partners)[0], (0, None, None))
    )
    jax.block_until_ready(run(scenes, road, u))
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(run(scenes, road, u))
        best = min(best, time.perf_counter() - t0)
    return best / (batch * frames) * 1e6


def _env_ms_per_step(steps: int) -> float:
    from mpcbuilder.driving.envs.highway_gym import TrafficAroundEgoEnv

    env = TrafficAroundEgoEnv()
    env.reset(seed=0)
    action = np.zeros(2)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(action)
    dt = time.perf_counter() - t0
    env.close()
    return dt / steps * 1e3


def benchmark(args: argparse.Namespace) -> None:
    """Print the per-scene-step costs."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    print(f"machine: {cpus} usable CPUs (os.cpu_count {os.cpu_count()}), load average {load}")
    ms = _env_ms_per_step(args.env_steps)
    print(f"highway-env env.step (41 vehicles, 1 frame): {ms * 1e3:.0f} us per scene-step")
    for batch in args.batch:
        us = _jax_us_per_scene_step(batch, args.frames, args.repeats, args.partners)
        print(
            f"JAX float32, B = {batch:5d}, scan over {args.frames} frames: "
            f"{us:.1f} us per scene-step ({ms * 1e3 / us:.0f}x fewer than env.step)"
        )


def equivalence(args: argparse.Namespace) -> None:
    """Print the port's largest deviation from highway-env on the project's seeds."""
    import jax
    import jax.numpy as jnp
    from highway_env import utils

    from mpcbuilder.driving import traffic as T
    from mpcbuilder.driving.envs.highway_gym import TrafficAroundEgoEnv

    frames = round(args.seconds * 20)
    u = np.zeros((frames, 2))
    u[:, 0], u[20:40, 1], u[40:60, 1] = 0.3, 0.04, -0.04
    si = np.array(
        [
            [utils.lmap(a, [-1, 1], [-5, 5]), utils.lmap(d, [-1, 1], [-np.pi / 4, np.pi / 4])]
            for a, d in u
        ]
    )
    fields = T.STATE_FIELDS
    for seed in args.seeds:
        env = TrafficAroundEgoEnv()
        env.reset(seed=seed)
        runs = {}
        for bits in (64, 32):
            with jax.enable_x64(bits == 64):
                scene, road = T.scene_from_env(env)
                _, (traj, info) = jax.jit(T.rollout)(scene, road, jnp.asarray(si, scene.x.dtype))
                runs[bits] = (
                    np.stack([np.asarray(getattr(traj, f), np.float64) for f in fields], -1),
                    info,
                )
        vehicles = list(env.road.vehicles)
        ref = []
        for a in u:
            env.step(a)
            ref.append(T.env_states(vehicles))
        env.close()
        ref = np.asarray(ref, dtype=np.float64)
        for bits, (states, info) in runs.items():
            err = np.abs(states[..., :4] - ref[..., :4]).max(axis=(0, 1))
            same = (
                np.array_equal(states[..., 4], ref[..., 4])
                and np.array_equal(states[:, 1:, 5], ref[:, 1:, 5])
                and np.array_equal(states[..., 6], ref[..., 6])
            )
            print(
                f"seed {seed} float{bits} {frames} frames: max |err| x {err[0]:.2e} m, "
                f"y {err[1]:.2e} m, "
                f"heading {err[2]:.2e} rad, speed {err[3]:.2e} m/s; lane changes "
                f"{int(info.lane_change.sum())}, aborts {int(info.abort.sum())}, crashes "
                f"{int(info.crash.sum())}; lanes/targets/crash flags every frame equal: {same}"
            )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 1024])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--env-steps", type=int, default=200)
    parser.add_argument("--partners", type=int, default=8, help="collision partners (0: all)")
    parser.add_argument("--equivalence", action="store_true")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args(argv)
    args.partners = args.partners or None
    (equivalence if args.equivalence else benchmark)(args)


if __name__ == "__main__":
    main()
