"""``paper_table.py --engine jax``: the MPC methods' episodes as batched in-graph programs.

The same specs, JSONL, resume and report as :func:`~benchmarks.experiment.runner.run_experiment`,
with another way to run the episodes: the specs of one condition and method share a
builder and a planner, and run in batches of ``batch`` seeds as one compiled program each
(:class:`~benchmarks.experiment.jax_engine.JaxEngine`, one compilation per batch size), in
this process with all its cores. A batch's rows are appended to the JSONL as soon as it
ends, so an interrupted run loses at most the batch under way and resumes from the
episodes the file holds. A spec's key includes ``engine: "jax"``: its rows never stand in
for the highway-env loop's. Rows are built as the workers build theirs
(:func:`~benchmarks.experiment.worker.episode_outcome`, :func:`episode_row`); the timing
fields differ: ``wall_s`` is the batch's wall time (compilation excluded) over its
episodes, ``compile_s`` a new batch size's compilation (charged to the batch's first
episode), and there are no per-step latencies (the program has no host steps).

Only what the program runs is accepted: ``mpcbuilder`` and ``direct`` with the offline
planner, no feasibility menu; LVLM2PID stays on highway-env (its controller is
highway-env's own), which ``paper_table.py`` runs beside.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import time
import traceback
from collections.abc import Sequence
from pathlib import Path

from benchmarks.experiment.conditions import EpisodeSpec
from benchmarks.experiment.records import Appender, failure_record
from benchmarks.experiment.runner import ExperimentResult, pending_specs
from benchmarks.experiment.settings import RunSettings, default_workers

__all__ = ["check_specs", "run_experiment_jax"]


def check_specs(specs: Sequence[EpisodeSpec]) -> None:
    """Raise ValueError for a spec the in-graph engine cannot run."""
    for s in specs:
        if s.method not in ("mpcbuilder", "direct"):
            raise ValueError(f"the JAX engine runs the MPC methods, not {s.method!r}")
        if s.planner.get("kind") != "offline":
            raise ValueError(
                f"the JAX engine runs the offline planner (its in-graph twin), not "
                f"{s.planner.get('kind')!r}"
            )
        if (s.builder or {}).get("menu"):
            raise ValueError(
                "the JAX engine has no feasibility menu (condition " + s.condition + ")"
            )


def _group(spec: EpisodeSpec) -> str:
    return json.dumps(
        [spec.condition, spec.method, spec.builder, spec.planner, spec.max_steps, spec.scenario],
        sort_keys=True,
    )


def run_experiment_jax(
    specs: Sequence[EpisodeSpec],
    jsonl: str | Path,
    *,
    batch: int = 32,
    settings: RunSettings | None = None,
    progress: bool = True,
    retry_failed: bool = False,
) -> ExperimentResult:
    """Run every spec (``engine == "jax"``) the JSONL does not hold yet, in batches.

    Args:
      specs: MPC-method specs with the offline planner (see :func:`check_specs`).
      jsonl: the per-episode results file.
      batch: episodes per program.
      settings: the code fingerprint for the rows (other fields unused).
      progress: a progress bar over episodes.
      retry_failed: run again the episodes recorded as failed.
    """
    from tqdm import tqdm

    from benchmarks.experiment.factories import make_builder, make_planner
    from benchmarks.experiment.jax_engine import JaxEngine
    from benchmarks.experiment.worker import episode_outcome, episode_row
    from mpcbuilder.driving.envs import HighwayConfig
    from mpcbuilder.driving.envs.metrics import jsonable

    if batch < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    check_specs(specs)
    t0 = time.perf_counter()
    settings = settings if settings is not None else RunSettings()
    pending = pending_specs(specs, Path(jsonl), settings.code, retry_failed)
    unique, done, failures, todo = pending.unique, pending.done, pending.failures, pending.todo
    groups: dict[str, list[EpisodeSpec]] = {}
    for spec in todo:
        groups.setdefault(_group(spec), []).append(spec)
    ident = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "cores": default_workers(),
    }
    failed: list[tuple[EpisodeSpec, str]] = []
    ran = 0
    with (
        Appender(Path(jsonl)) as out,
        tqdm(
            total=len(todo), desc="episodes", unit="ep", disable=not progress, file=sys.stderr
        ) as bar,
    ):
        for members in groups.values():
            first = members[0]
            engine = JaxEngine(
                make_builder(first),
                make_planner(first),
                HighwayConfig(**(first.scenario or {})),
                steps=first.max_steps,
            )
            for i in range(0, len(members), batch):
                chunk = members[i : i + batch]
                seeds = [s.seed for s in chunk]
                try:
                    logs, wall, compile_s = engine.logs(seeds)
                except Exception as err:  # noqa: BLE001 - recorded, the run goes on
                    text = traceback.format_exc()
                    for s in chunk:
                        record = failure_record(
                            s,
                            [f"error: {type(err).__name__}: {err}"],
                            text,
                            wall_s=0.0,
                            backend="jax",
                            code=settings.code,
                        )
                        out.write(record)
                        failures[s.key] = record
                        failed.append((s, text))
                    bar.update(len(chunk))
                    continue
                for j, (s, log) in enumerate(zip(chunk, logs, strict=True)):
                    if log is None:  # a non-finite control: not a result
                        record = failure_record(
                            s,
                            ["error: the controller returned a non-finite control"],
                            "",
                            wall_s=wall / len(chunk),
                            backend="jax",
                            code=settings.code,
                        )
                        out.write(record)
                        failures[s.key] = record
                        failed.append((s, record["reason"]))
                        continue
                    outcome = {
                        **episode_outcome(log, engine.lane_centers, engine.n_steps),
                        "planner_stats": None,
                        "controller_latency_ms": {},
                        "compilations": int(compile_s > 0 and j == 0),
                        "compile_s": compile_s if j == 0 else 0.0,
                        "engine": "jax",
                        "batch_size": len(chunk),
                    }
                    row = jsonable(episode_row(s, outcome, 0.0, ident, "jax", settings.code))
                    row["wall_s"] = wall / len(chunk)
                    out.write(row)
                    done[s.key] = row
                    failures.pop(s.key, None)
                    ran += 1
                bar.set_postfix_str(
                    f"{first.condition}/{first.method}: {len(chunk)} in {wall:.0f} s"
                )
                bar.update(len(chunk))
    return ExperimentResult(
        rows={k: done[k] for k in unique if k in done},
        ran=ran,
        failed=failed,
        wall_s=time.perf_counter() - t0,
        backend="jax",
        workers=1 if todo else 0,
        stale=pending.stale,
        failures={k: failures[k] for k in unique if k in failures and k not in done},
    )
