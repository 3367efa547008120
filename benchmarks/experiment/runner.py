"""Run the experiment's episodes that the JSONL does not hold yet, on a process pool or Ray.

:func:`run_experiment` is the one entry point: it reads the JSONL
(:mod:`~benchmarks.experiment.records`), orders what is left, and hands it to a driver —
the process pool (:mod:`~benchmarks.experiment.pool`) or Ray
(:mod:`~benchmarks.experiment.ray_driver`) — whose workers
(:mod:`~benchmarks.experiment.worker`) all run the same code with the same settings
(:mod:`~benchmarks.experiment.settings`), so an episode's outcome does not depend on the
backend or the worker; only the timing fields (:data:`NON_OUTCOME_FIELDS`) do. In-graph
episodes (``EpisodeSpec.engine == "jax"``) go to the same workers in batches, one compiled
program per batch (:mod:`~benchmarks.experiment.batches`).

Long runs meet dead workers and hung episodes. Neither stops the run: a worker that dies
(out of memory, a segfault in native code, a kill) is replaced, an episode past
``RunSettings.episode_timeout_s`` has its worker killed and replaced, and the episode is
tried again once; an episode that fails its last attempt is written to the JSONL as a
failure record with its reason (:mod:`~benchmarks.experiment.attempts`). The report counts
those per condition and method.

Resume. A run skips every episode the JSONL already has a line for, so an interrupted run
picks up where it stopped and a finished run started again does nothing. That includes
failure records: an episode recorded failed stays failed (the report keeps counting it) and
is run again only when asked (``retry_failed``, ``--retry-failed``). A torn last line
(killed mid-write) is ignored and rerun. Resume assumes the library code did not change in
between; every row carries a fingerprint of the code (``code``), the report warns when the
rows it reads disagree, and :func:`run_experiment` counts the rows it reuses from other
code (``ExperimentResult.stale``) so the command line can say so before anyone reads a
table of old numbers.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from benchmarks.experiment.attempts import Ledger
from benchmarks.experiment.batches import Task, check_in_graph, describe, tasks
from benchmarks.experiment.conditions import EpisodeSpec
from benchmarks.experiment.records import Appender, load_records, load_rows
from benchmarks.experiment.settings import (
    NON_OUTCOME_FIELDS,
    RunSettings,
    code_fingerprint,
    comparable,
    default_workers,
    worker_env,
)
from benchmarks.experiment.worker import run_spec

__all__ = [
    "NON_OUTCOME_FIELDS",
    "ExperimentResult",
    "RunSettings",
    "code_fingerprint",
    "comparable",
    "load_records",
    "load_rows",
    "pending_specs",
    "run_experiment",
    "run_spec",
    "worker_env",
]

#: Cost order for scheduling (longest first keeps the pool busy at the end).
_COST = {"mpcbuilder": 0, "direct": 1, "pid": 2}


@dataclasses.dataclass
class ExperimentResult:
    """The outcome of :func:`run_experiment`.

    Attributes:
      rows: key -> JSONL row, for every requested episode that finished (now or before).
      ran: episodes finished by this call (the others were found in the JSONL).
      failed: ``(spec, reason and last traceback)`` of episodes this call recorded failed.
      wall_s: wall time of this call.
      backend: ``"pool"`` or ``"ray"``.
      workers: worker processes used (0 when nothing ran).
      stale: rows found in the JSONL whose code fingerprint is not ``settings.code``
        (reused as they are; 0 when ``settings.code`` is empty).
      failures: key -> failure record, for every requested episode recorded failed (by
        this call or an earlier one) and not finished since.
      retried: failed attempts that this call ran again.
    """

    rows: dict[str, dict[str, Any]]
    ran: int
    failed: list[tuple[EpisodeSpec, str]]
    wall_s: float
    backend: str
    workers: int
    stale: int = 0
    failures: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    retried: int = 0


@dataclasses.dataclass
class Pending:
    """What a JSONL holds of some specs, and what is left to run (:func:`pending_specs`)."""

    unique: dict[str, EpisodeSpec]  # key -> spec, duplicates dropped
    done: dict[str, dict[str, Any]]  # key -> row (every row of the file)
    failures: dict[str, dict[str, Any]]  # key -> failure record
    todo: list[EpisodeSpec]  # not done, and not failed unless retried
    stale: int  # requested rows found from other code than ``code``


def pending_specs(
    specs: Sequence[EpisodeSpec], jsonl: Path, code: str, retry_failed: bool
) -> Pending:
    """Read ``jsonl`` (creating its folder) and sort ``specs`` into done and to do."""
    jsonl.parent.mkdir(parents=True, exist_ok=True)
    unique: dict[str, EpisodeSpec] = {}
    for spec in specs:
        unique.setdefault(spec.key, spec)
    found = load_records(jsonl)
    done, failures = found.rows, found.failures
    stale = sum(1 for k in unique if code and k in done and done[k].get("code") != code)
    todo = [s for k, s in unique.items() if k not in done and (retry_failed or k not in failures)]
    return Pending(unique, done, failures, todo, stale)


def run_experiment(
    specs: Sequence[EpisodeSpec],
    jsonl: str | Path,
    *,
    workers: int | None = None,
    ray_address: str | None = None,
    settings: RunSettings | None = None,
    progress: bool = True,
    retry_failed: bool = False,
    batch: int = 32,
) -> ExperimentResult:
    """Run every episode of ``specs`` that ``jsonl`` does not hold yet, appending its line.

    Args:
      specs: the episodes (duplicate keys run once). In-graph ones (``engine == "jax"``)
        run in batches of ``batch`` (:mod:`~benchmarks.experiment.batches`), one compiled
        program per batch, each batch on one worker like an episode.
      jsonl: the per-episode results file (created if missing).
      workers: pool size (default: the machine's cores), or Ray's CPU count for a local
        Ray instance (and the number of actors: at most the cluster's CPUs).
      ray_address: None: a process pool; ``"local"``: a local Ray instance (or the one
        already initialised in this process); ``"auto"`` or an address: that Ray cluster
        (the repository is shipped as the tasks' working directory).
      settings: worker settings, timeout and attempts (default: no compilation cache, no
        timeout, one retry).
      progress: show a progress bar across episodes.
      retry_failed: run again the episodes the JSONL records as failed (default: they
        stay failed).
      batch: in-graph episodes per program.

    Returns:
      The rows and failure records of all requested episodes, and what this call did.
    """
    t0 = time.perf_counter()
    settings = settings if settings is not None else RunSettings()
    if not settings.episode_hook:  # a hook runs its own fake episodes, of any spec
        check_in_graph(specs)
    jsonl = Path(jsonl)
    pending = pending_specs(specs, jsonl, settings.code, retry_failed)
    unique, done, failures, stale = pending.unique, pending.done, pending.failures, pending.stale
    # stable: conditions and seeds keep their order within a method
    todo = sorted(pending.todo, key=lambda s: _COST[s.method])
    work = tasks(todo, batch)
    backend = "pool" if ray_address is None else "ray"
    n_workers = max(1, workers if workers is not None else default_workers())
    n_workers = min(n_workers, len(work)) if work else 0
    failed: list[tuple[EpisodeSpec, str]] = []
    retried = 0
    if todo:
        from tqdm import tqdm

        with (
            Appender(jsonl) as out,
            tqdm(
                total=len(todo), desc="episodes", unit="ep", disable=not progress, file=sys.stderr
            ) as bar,
        ):

            def on_row(row: dict[str, Any]) -> None:
                done[row["key"]] = row
                failures.pop(row["key"], None)
                bar.set_postfix_str(
                    f"{row['method']} seed {row['seed']}: " + ("ok" if row["success"] else "FAIL"),
                    refresh=False,
                )
                bar.update()

            def on_failure(spec: EpisodeSpec, record: dict[str, Any]) -> None:
                failures[spec.key] = record
                failed.append((spec, f"{record['reason']}\n{record['traceback']}"))
                bar.write(
                    f"episode {spec.method} seed {spec.seed} ({spec.condition}) failed "
                    f"{record['attempts']} attempts, recorded as failed: {record['reason']}\n"
                    f"{record['traceback']}"
                )
                bar.update()

            def on_retry(task: Task, reason: str) -> None:
                bar.write(f"{describe(task)}: {reason}; trying again")

            ledger = Ledger(out, settings, backend, on_row, on_failure, on_retry)
            if backend == "pool":
                from benchmarks.experiment.pool import run_pool

                run_pool(work, n_workers, settings, ledger)
            else:
                from benchmarks.experiment.ray_driver import run_ray

                n_workers = run_ray(work, ray_address, workers, settings, ledger)
            retried = ledger.retried
    return ExperimentResult(
        rows={k: done[k] for k in unique if k in done},
        ran=len(todo) - len(failed),
        failed=failed,
        wall_s=time.perf_counter() - t0,
        backend=backend,
        workers=n_workers,
        stale=stale,
        failures={k: failures[k] for k in unique if k in failures and k not in done},
        retried=retried,
    )
