"""Inside a worker process: build an episode's adapter and builder once, run it, make its row.

Both backends call the same two steps on the same
:class:`~benchmarks.experiment.conditions.EpisodeSpec` values: :func:`prepare_spec` (the
setup phase) and :func:`run_spec` (the episode phase, which also prepares when that was not
done), so a driver can time the two phases apart (``RunSettings.episode_timeout_s``).

JAX and highway-env are not fork-safe (JAX's runtime threads do not survive a ``fork``), so
the workers are spawned and each builds its own adapters and builders. A worker keeps them
between episodes: a builder's compiled MPC steps are reused by every later episode of that
worker (and shared with the worker's other builders of the same mode, see
:class:`mpcbuilder.MPCBuilder`). Each builder is warmed up once when the worker first needs
it: by default every structure of the road (:meth:`mpcbuilder.MPCBuilder.warmup`), or, for
CI-sized runs, only the steady-state one, the others compiling when an episode first meets
them. Steps that compiled anyway are left out of the latency percentiles and counted instead
(``compilations``, ``compile_s``), so the percentiles are the steady-state controller
latency whatever a worker happened to run before. An XLA persistent compilation cache
(``jax_cache_dir``, :func:`mpcbuilder.enable_persistent_cache`) lets a worker load what
another worker, or an earlier run, already compiled.

A task can also be a :class:`~benchmarks.experiment.batches.Batch` of in-graph episodes,
which the worker hands to its :class:`~benchmarks.experiment.batch_worker.BatchWorker`.

A pool worker is pinned to the core its driver gives it; a Ray worker takes core
``pid mod cores`` of its host (Ray does not say which worker slot it is, so two may share a
core: slower, never different).
"""

from __future__ import annotations

import importlib
import os
import socket
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks.experiment.batches import Batch, Task
from benchmarks.experiment.conditions import EpisodeSpec
from benchmarks.experiment.factories import (
    builder_key,
    make_adapter,
    make_builder,
    make_loop_config,
    make_planner,
    scenario_key,
)
from benchmarks.experiment.rows import episode_outcome, episode_row
from benchmarks.experiment.settings import RunSettings

__all__ = ["Worker", "prepare_spec", "run_spec"]


def _free_road() -> Any:
    from mpcbuilder.driving.scene import Observation

    return Observation(
        0.0, ego=(0.0, 4.0, 0.0, 25.0), vehicles=np.zeros((0, 4)), lane_centers=(0.0, 4.0, 8.0)
    )


def _hook(name: str) -> Callable[[EpisodeSpec, str], dict[str, Any] | None]:
    module, _, function = name.partition(":")
    return getattr(importlib.import_module(module), function)


class Worker:
    """Per-process state: adapters and builders, built and warmed up once."""

    def __init__(self, settings: RunSettings, backend: str, core: int | None = None) -> None:
        self.cores = None
        # Only worker processes are pinned (a pool worker gets its core, a Ray worker picks
        # one); run_spec called in a user's own process leaves that process alone.
        if settings.pin_cores and (core is not None or backend == "ray"):
            from mpcbuilder.runtime import available_cpus, use_cpus

            if core is None:
                cores = available_cpus()
                core = cores[os.getpid() % len(cores)]
            self.cores = list(use_cpus(core))
        if settings.jax_cache_dir:
            from mpcbuilder.runtime import enable_persistent_cache

            enable_persistent_cache(settings.jax_cache_dir)
        self.settings = settings
        self.backend = backend
        self.adapters: dict[Any, Any] = {}
        self.builders: dict[Any, Any] = {}
        self.setup_s: dict[str, float] = {}  # spec key -> setup time not yet in a row
        self.ident = {"pid": os.getpid(), "host": socket.gethostname(), "cores": self.cores}
        self._batches: Any = None  # the BatchWorker, made when a batch first comes

    @property
    def batches(self) -> Any:
        """The in-graph engines of this worker (:mod:`~benchmarks.experiment.batch_worker`)."""
        if self._batches is None:
            from benchmarks.experiment.batch_worker import BatchWorker

            hook = _hook(self.settings.episode_hook) if self.settings.episode_hook else None
            self._batches = BatchWorker(self._row, hook)
        return self._batches

    def resources(self, spec: EpisodeSpec) -> tuple[Any, Any, float]:
        t0 = time.perf_counter()
        skey = scenario_key(spec)
        if skey not in self.adapters:
            adapter = make_adapter(spec)
            adapter.reset(0)  # imports and builds highway-env's road once
            self.adapters[skey] = adapter
        bkey = builder_key(spec)
        builder = None
        if bkey is not None:
            if bkey not in self.builders:
                builder = make_builder(spec)
                if self.settings.warmup == "full":
                    # Every structure of the road (does not touch the builder's state).
                    builder.warmup(self.adapters[skey].observe(image=False))
                else:
                    obs = _free_road()
                    builder.reset(obs, key=0)
                    builder.step(obs)  # the steady-state structure only
                self.builders[bkey] = builder
            builder = self.builders[bkey]
        return self.adapters[skey], builder, time.perf_counter() - t0

    def prepare(self, spec: Task) -> None:
        """The setup phase: build (once) what the episode (or batch) needs."""
        if isinstance(spec, Batch):
            self.batches.prepare(spec)
            return
        t0 = time.perf_counter()
        if self.settings.episode_hook:
            _hook(self.settings.episode_hook)(spec, "setup")
        else:
            self.resources(spec)
        self.setup_s[spec.key] = self.setup_s.get(spec.key, 0.0) + time.perf_counter() - t0

    def run(self, spec: Task) -> Any:
        """The episode phase: run it and return its JSONL row (a batch: see
        :meth:`~benchmarks.experiment.batch_worker.BatchWorker.run`)."""
        if isinstance(spec, Batch):
            return self.batches.run(spec)
        if self.settings.episode_hook:  # JSON-ready by the hook's contract
            outcome = _hook(self.settings.episode_hook)(spec, "episode") or {}
            return self._row(spec, outcome, self.setup_s.pop(spec.key, 0.0))
        # Imported here, not at the top: mpcbuilder imports JAX, which must see the
        # worker's environment (worker_env) first.
        from mpcbuilder.driving.envs.episode import run_episode
        from mpcbuilder.driving.envs.metrics import jsonable, latency_percentiles_ms

        adapter, builder, setup_s = self.resources(spec)
        setup_s += self.setup_s.pop(spec.key, 0.0)
        planner = make_planner(spec)
        counts: list[int] = []

        def count_compilations(adapter, obs, report, log) -> None:
            counts.append(builder.compilations)

        start = builder.compilations if builder is not None else 0
        try:
            log = run_episode(
                adapter,
                planner,
                builder,
                make_loop_config(spec),
                seed=spec.seed,
                on_step=count_compilations if builder is not None else None,
            )
            stats = getattr(planner, "episode_stats", None)
            planner_stats = stats() if callable(stats) else None
        finally:
            close = getattr(planner, "close", None)
            if close is not None:
                close()  # a local model's server must not outlive its episode
        n_steps = adapter.n_steps
        if spec.max_steps is not None:
            n_steps = min(spec.max_steps, n_steps)
        lanes = adapter.observe(image=False).lane_centers
        latency = np.asarray(log.latency_s, dtype=np.float64)
        compiled = np.zeros(latency.size, bool)
        if counts:
            compiled = np.diff(np.asarray([start, *counts])) > 0
        outcome = {
            **episode_outcome(log, lanes, n_steps),
            "planner_stats": planner_stats,
            # Timing (NON_OUTCOME_FIELDS): compile steps are excluded from the percentiles.
            "controller_latency_ms": latency_percentiles_ms(latency[~compiled]),
            "compilations": int(compiled.sum()),
            "compile_s": float(latency[compiled].sum()),
        }
        return jsonable(self._row(spec, outcome, setup_s))

    def _row(self, spec: EpisodeSpec, outcome: dict[str, Any], setup_s: float) -> dict[str, Any]:
        return episode_row(spec, outcome, setup_s, self.ident, self.backend, self.settings.code)


_WORKER: Worker | None = None


def init_worker(
    env: dict[str, str], settings: RunSettings, backend: str, core: int | None
) -> Worker:
    """Set this process up as a worker: the environment *before* JAX is imported, a core."""
    global _WORKER
    os.environ.update(env)
    _WORKER = Worker(settings, backend, core)
    return _WORKER


def _worker(settings: RunSettings, backend: str) -> Worker:
    global _WORKER
    if _WORKER is None:
        _WORKER = Worker(settings, backend)
    return _WORKER


def prepare_spec(spec: EpisodeSpec, settings: RunSettings, backend: str = "pool") -> None:
    """The setup phase of one episode in this process (optional: :func:`run_spec` does it)."""
    _worker(settings, backend).prepare(spec)


def run_spec(spec: EpisodeSpec, settings: RunSettings, backend: str = "pool") -> dict[str, Any]:
    """Run one episode in this process (the unit of work of both backends).

    The process's worker state (adapters, compiled builders) is created on first use and
    reused by later calls.

    Returns:
      The episode's JSONL row.
    """
    return _worker(settings, backend).run(spec)
