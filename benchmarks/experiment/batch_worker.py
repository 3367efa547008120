"""Inside a worker process: a :class:`~benchmarks.experiment.batches.Batch` as one program.

A worker keeps one :class:`~benchmarks.experiment.jax_engine.JaxEngine` per group of
episodes (condition, method and settings) and, in it, one compiled program per batch size,
so a pool worker compiles a run's program once (or loads it from the persistent cache)
and runs batch after batch with it. The setup phase spawns the batch's scenes from
highway-env and compiles; the episode phase runs the program and makes one JSONL row per
episode, as the highway-env workers make theirs
(:func:`~benchmarks.experiment.rows.episode_outcome`). The timing fields differ:
``wall_s`` is the batch's wall time (compilation excluded) over its episodes,
``compile_s`` and ``setup_s`` are charged to the batch's first episode, and there are no
per-step latencies (the program has no host steps).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from benchmarks.experiment.batches import Batch, group
from benchmarks.experiment.conditions import EpisodeSpec
from benchmarks.experiment.rows import episode_outcome

__all__ = ["BatchWorker"]

#: One episode's result in a batch: ``("row", row)`` or ``("error", reason, text)``.
Result = tuple[Any, ...]


class BatchWorker:
    """A worker's in-graph engines, one per group, built and compiled once.

    Args:
      make_row: ``(spec, outcome, setup_s) -> row``, the worker's row for an outcome.
      hook: the runner's episode hook (``RunSettings.episode_hook``), run per episode of
        the batch instead of the program (fault tests).
    """

    def __init__(
        self,
        make_row: Callable[[EpisodeSpec, dict[str, Any], float], dict[str, Any]],
        hook: Callable[[EpisodeSpec, str], dict[str, Any] | None] | None = None,
    ) -> None:
        self.make_row, self.hook = make_row, hook
        self.engines: dict[str, Any] = {}
        self.setup_s: dict[str, float] = {}  # batch key -> setup time not yet in a row

    def engine(self, spec: EpisodeSpec) -> Any:
        """The engine of ``spec``'s group (built on first use)."""
        key = group(spec)
        if key not in self.engines:
            from benchmarks.experiment.factories import make_builder, make_planner
            from benchmarks.experiment.jax_engine import JaxEngine
            from mpcbuilder.driving.envs import HighwayConfig

            self.engines[key] = JaxEngine(
                make_builder(spec),
                make_planner(spec),
                HighwayConfig(**(spec.scenario or {})),
                steps=spec.max_steps,
            )
        return self.engines[key]

    def prepare(self, batch: Batch) -> None:
        """The setup phase: the scenes and the program (compiled once per batch size)."""
        t0 = time.perf_counter()
        if self.hook is not None:
            for spec in batch.specs:
                self.hook(spec, "setup")
        else:
            self.engine(batch.specs[0]).prepare(batch.seeds)
        self.setup_s[batch.key] = self.setup_s.get(batch.key, 0.0) + time.perf_counter() - t0

    def run(self, batch: Batch) -> list[Result]:
        """The episode phase: the program, then one result per episode."""
        setup_s = self.setup_s.pop(batch.key, 0.0)
        if self.hook is not None:
            return [
                ("row", self.make_row(s, self.hook(s, "episode") or {}, setup_s if j == 0 else 0.0))
                for j, s in enumerate(batch.specs)
            ]
        from mpcbuilder.driving.envs.metrics import jsonable

        engine = self.engine(batch.specs[0])
        logs, wall, compile_s = engine.logs(batch.seeds)
        results: list[Result] = []
        for j, (spec, log) in enumerate(zip(batch.specs, logs, strict=True)):
            if log is None:  # not a result; the program is deterministic, so no retry
                results.append(("error", "error: the controller returned a non-finite control", ""))
                continue
            outcome = {
                **episode_outcome(log, engine.lane_centers, engine.n_steps),
                "planner_stats": None,
                "controller_latency_ms": {},
                "compilations": int(compile_s > 0 and j == 0),
                "compile_s": compile_s if j == 0 else 0.0,
                "engine": "jax",
                "batch_size": len(batch.specs),
            }
            own_setup = max(0.0, setup_s - compile_s) if j == 0 else 0.0  # compile_s is apart
            row = jsonable(self.make_row(spec, outcome, own_setup))
            row["wall_s"] = wall / len(batch.specs)
            results.append(("row", row))
        return results
