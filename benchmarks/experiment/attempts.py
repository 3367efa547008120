"""An episode's attempts: retried while attempts remain, then recorded as failed.

Both drivers (:mod:`~benchmarks.experiment.pool`, :mod:`~benchmarks.experiment.ray_driver`)
report the end of every attempt to one :class:`Ledger`, which writes the JSONL line and
decides whether the episode runs again. An attempt ends in one of four ways:

- a row: the episode finished; its row (with ``attempts``) is appended;
- ``"worker died (...)"``: the worker process died under it (out of memory, a segfault in
  native code, a kill); the driver has replaced the worker;
- ``"timeout"``: its setup or its episode ran past ``RunSettings.episode_timeout_s``; the
  driver has killed the worker and replaced it;
- ``"error: <exception>"``: the episode raised (the worker lives on).

Any failure is retried while the episode has attempts left (``RunSettings.attempts``, 2 by
default: one retry), on a fresh or another worker; after the last one a failure record
(:func:`~benchmarks.experiment.records.failure_record`) is appended instead of a row.

A task is one episode or a :class:`~benchmarks.experiment.batches.Batch` of in-graph
episodes. A batch's attempt ends as a whole (its episodes share one program and one
process), so its episodes are retried together and, after the last attempt, each gets a
failure record; a finished batch answers one result per episode, and an episode the
program could not finish (a non-finite control) is recorded failed at once: the program is
deterministic, so a retry would only repeat it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from benchmarks.experiment.batches import Batch, Task, episodes
from benchmarks.experiment.conditions import EpisodeSpec
from benchmarks.experiment.records import Appender, failure_record
from benchmarks.experiment.settings import RunSettings

__all__ = [
    "TIMEOUT",
    "WORKER_START_S",
    "Ledger",
    "died",
    "error_reason",
    "start_budget",
    "task_budget",
]

#: The reason of an attempt that ran past the timeout.
TIMEOUT = "timeout"

#: How long a new worker may take to start (spawn, imports, pinning) before its first
#: episode's setup begins, whenever an episode timeout is set. Not the episode's time: a
#: worker start is slower on a loaded machine, and a short ``episode_timeout_s`` must
#: not fail an episode for it; a worker that has not started in five minutes is broken.
WORKER_START_S = 300.0


def start_budget(timeout_s: float) -> float:
    """The start phase's limit for an episode timeout of ``timeout_s`` (inf: none)."""
    return max(WORKER_START_S, timeout_s)


def task_budget(task: Task, timeout_s: float) -> float:
    """A phase's limit for ``task``: the episode's limit times its episodes (inf: none)."""
    return timeout_s * len(episodes(task))


def died(exitcode: int | None) -> str:
    """The reason of an attempt whose worker process died with ``exitcode``."""
    import signal

    if exitcode is None:
        return "worker died"
    if exitcode < 0:
        try:
            return f"worker died (signal {signal.Signals(-exitcode).name})"
        except ValueError:
            return f"worker died (signal {-exitcode})"
    return f"worker died (exit code {exitcode})"


def error_reason(exc: BaseException) -> str:
    """The reason of an attempt that raised ``exc`` (one line, at most 200 characters)."""
    text = f"error: {type(exc).__name__}: {exc}".splitlines()[0]
    return text if len(text) <= 200 else text[:197] + "..."


class Ledger:
    """The attempts of every task of one run, and their episodes' JSONL lines.

    Args:
      out: the JSONL appender.
      settings: the run's settings (``attempts``, ``code``).
      backend: ``"pool"`` or ``"ray"``.
      on_row: called with every finished episode's row (after it is on disk).
      on_failure: called with ``(spec, failure record)`` of every episode that failed its
        last attempt (after it is on disk).
      on_retry: called with ``(task, reason)`` of every failed attempt that is retried.
    """

    def __init__(
        self,
        out: Appender,
        settings: RunSettings,
        backend: str,
        on_row: Callable[[dict[str, Any]], None],
        on_failure: Callable[[EpisodeSpec, dict[str, Any]], None],
        on_retry: Callable[[Task, str], None] = lambda task, reason: None,
    ) -> None:
        self.out = out
        self.settings = settings
        self.backend = backend
        self.on_row, self.on_failure, self.on_retry = on_row, on_failure, on_retry
        self.reasons: dict[str, list[str]] = {}
        self.t0: dict[str, float] = {}
        self.retried = 0  # episode attempts run again

    def start(self, task: Task) -> None:
        """An attempt of ``task`` begins (the first one starts its episodes' wall clocks)."""
        for spec in episodes(task):
            self.t0.setdefault(spec.key, time.perf_counter())

    def finished(self, task: Task, result: Any) -> None:
        """An attempt of ``task`` finished.

        Args:
          result: an episode's row; for a batch, one ``("row", row)`` or
            ``("error", reason, text)`` per episode, in order.
        """
        if not isinstance(task, Batch):
            self._row(task, result)
            return
        if len(result) != len(task.specs):
            raise ValueError(f"{len(task.specs)} episodes, {len(result)} results")
        for spec, (kind, *payload) in zip(task.specs, result, strict=True):
            if kind == "row":
                self._row(spec, payload[0])
            else:
                self._record(spec, [*self.reasons.get(spec.key, []), payload[0]], payload[1])

    def failed(self, task: Task, reason: str, text: str = "") -> bool:
        """An attempt of ``task`` failed (all its episodes with it).

        Returns:
          True when the driver must run ``task`` again; False when its episodes are
          recorded failed.
        """
        specs = episodes(task)
        for spec in specs:
            self.reasons.setdefault(spec.key, []).append(reason)
        if len(self.reasons[specs[0].key]) < self.settings.attempts:
            self.retried += len(specs)
            self.on_retry(task, reason)
            return True
        for spec in specs:
            self._record(spec, self.reasons[spec.key], text)
        return False

    def _row(self, spec: EpisodeSpec, row: dict[str, Any]) -> None:
        row = {**row, "attempts": len(self.reasons.get(spec.key, ())) + 1}
        self.out.write(row)
        self.on_row(row)

    def _record(self, spec: EpisodeSpec, reasons: list[str], text: str) -> None:
        wall = time.perf_counter() - self.t0.get(spec.key, time.perf_counter())
        record = failure_record(
            spec, reasons, text, wall_s=wall, backend=self.backend, code=self.settings.code
        )
        self.out.write(record)
        self.on_failure(spec, record)
