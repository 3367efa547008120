"""The experiment's MPC methods on the in-graph engine (:mod:`mpcbuilder.driving.closed_loop`).

The scenes are highway-env's own spawn for each seed (:func:`scene_from_env` right after
``reset(seed)``), so the seeds give the scenes the highway-env engine drives; the
controller is :func:`highway_builder`'s, read into arrays (:func:`controller`); the
planner is the offline planner's twin (:mod:`planner.hurried_jax`). Episodes run in
batches of ``batch`` as one compiled program each (one compilation per batch size), and
each episode is summarised as a highway-env episode is (:func:`episode_outcome`), so a
row has the highway-env engine's keys.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.experiment.rows import episode_outcome
from mpcbuilder.driving.closed_loop import controller, episode_logs, loop_settings, run_episodes
from mpcbuilder.driving.envs import HighwayAdapter, HighwayConfig
from mpcbuilder.driving.envs.highway_setup import highway_builder
from mpcbuilder.driving.envs.metrics import jsonable
from mpcbuilder.driving.traffic import scene_from_env
from planner.hurried import HurriedDriverPlanner
from planner.hurried_jax import graph_planner

__all__ = ["JaxEngine", "spawn_scenes"]

METHODS = ("mpcbuilder", "direct")


def spawn_scenes(config: HighwayConfig, seeds: Sequence[int]) -> tuple[Any, Any]:
    """highway-env's initial scene of every seed, stacked: ``(scenes, road)``."""
    adapter = HighwayAdapter(config)
    scenes = []
    try:
        for seed in seeds:
            adapter.reset(int(seed))
            scene, road = scene_from_env(adapter.unwrapped)
            scenes.append(scene)
    finally:
        adapter.close()
    return jax.tree.map(lambda *x: jnp.stack(x), *scenes), road


class JaxEngine:
    """Runs batches of episodes of one MPC method on the in-graph engine.

    Args:
      builder: the host :class:`~mpcbuilder.driving.MPCBuilder` whose configuration the
        program runs (``use_switcher`` picks the method: LVLM-MPCBuilder or LVLM2MPC).
      planner: the host offline planner whose settings its twin takes.
      config: the scenario (default: the paper's).
      steps: control steps per episode (None: the scenario's).
      schedule, chunk: :func:`run_episodes`' solve schedule.
    """

    def __init__(
        self,
        builder: Any,
        planner: HurriedDriverPlanner,
        config: HighwayConfig | None = None,
        steps: int | None = None,
        schedule: str = "gather",
        chunk: int | None = None,
    ) -> None:
        self.config = config if config is not None else HighwayConfig()
        self.method = "mpcbuilder" if builder.use_switcher else "direct"
        self.schedule, self.chunk = schedule, chunk
        self._controller = controller(builder)
        self._planner = graph_planner(planner)
        settings = loop_settings(self.config, self.method)
        if steps is not None:
            settings = dataclasses.replace(settings, n_steps=min(steps, settings.n_steps))
        self._settings = settings
        self._run = jax.jit(run_episodes, static_argnames=("schedule", "chunk"))
        self._programs: dict[int, Any] = {}  # compiled, by batch size
        self._prepared: tuple[Any, ...] | None = None  # (seeds, args, road, compile_s)

    @classmethod
    def paper(
        cls,
        method: str,
        safety_instruction: bool = True,
        recklessness: float | None = None,
        num_samples: int = 1024,
        steps: int | None = None,
        **options: Any,
    ) -> JaxEngine:
        """The experiment's method ``"mpcbuilder"`` or ``"direct"`` with its planner."""
        if method not in METHODS:
            raise ValueError(f"the JAX engine runs {METHODS}, got {method!r}")
        builder = highway_builder(num_samples=num_samples, use_switcher=method == "mpcbuilder")
        return cls(
            builder, HurriedDriverPlanner(safety_instruction, recklessness), steps=steps, **options
        )

    @property
    def n_steps(self) -> int:
        """Control steps per episode."""
        return self._settings.n_steps

    def prepare(self, seeds: Sequence[int]) -> float:
        """Spawn ``seeds``' scenes and compile the program for their batch size, ahead of
        :meth:`logs` (which does both itself when not done).

        Returns:
          The compilation's time, 0 when a batch of this size was compiled before.
        """
        scenes, road = spawn_scenes(self.config, seeds)
        args = (
            self._settings,
            self._planner,
            self._controller,
            road,
            scenes,
            jnp.asarray(seeds, jnp.int32),
        )
        compile_s = 0.0
        if len(seeds) not in self._programs:
            t0 = time.perf_counter()
            program = self._run.lower(*args, schedule=self.schedule, chunk=self.chunk).compile()
            compile_s = time.perf_counter() - t0
            self._programs[len(seeds)] = program
        self._prepared = (tuple(int(s) for s in seeds), args, road, compile_s)
        return compile_s

    def logs(self, seeds: Sequence[int]) -> tuple[list[Any], float, float]:
        """One batch (all ``seeds``) as one program.

        Returns:
          ``(logs, wall_s, compile_s)``: the episode logs, the run's wall time, and the
          compilation it needed first (by :meth:`prepare` or now; 0 when a batch of this
          size ran before).
        """
        if self._prepared is None or self._prepared[0] != tuple(int(s) for s in seeds):
            self.prepare(seeds)
        _, args, road, compile_s = self._prepared
        self._prepared = None
        program = self._programs[len(seeds)]
        t0 = time.perf_counter()
        out = jax.block_until_ready(program(*args))
        wall = time.perf_counter() - t0
        self.lane_centers = np.asarray(road.lane_y, float)
        logs = episode_logs(*out, seeds=seeds, method=self.method, dt=self.config.dt, wall_s=wall)
        return logs, wall, compile_s

    def run(
        self, seeds: Sequence[int], progress: Callable[[int], None] | None = None
    ) -> list[dict[str, Any]]:
        """One batch; one row per episode: the outcome fields of a highway-env episode's row
        (:func:`~benchmarks.experiment.rows.episode_outcome`), with ``engine: "jax"``."""
        logs, _, _ = self.logs(seeds)
        rows = []
        for seed, log in zip(seeds, logs, strict=True):
            if log is None:
                raise RuntimeError(f"episode {seed}: the controller returned a non-finite control")
            row = episode_outcome(log, self.lane_centers, self.n_steps)
            row["engine"] = "jax"
            rows.append(jsonable(row))
            if progress is not None:
                progress(1)
        return rows
