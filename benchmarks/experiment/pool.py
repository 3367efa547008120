"""The process-pool driver: spawned workers, one task each at a time, replaced when they die.

Not :class:`concurrent.futures.ProcessPoolExecutor`: when one of its workers dies, every
pending future fails with ``BrokenProcessPool`` and nothing says whose episode killed it,
and it cannot stop one task that hangs. Here each worker is a spawned process of its own
with a pipe to the parent, and the parent hands it one task at a time (an episode, or a
batch of in-graph episodes: :mod:`~benchmarks.experiment.batches`), so it always knows
which task a worker is running and since when:

- a new worker says ``ready`` once started (a start has its own limit,
  :data:`~benchmarks.experiment.attempts.WORKER_START_S`); the worker answers ``begin``
  when the episode's setup is done and then the row (or the exception's text); the setup
  and the episode each have ``RunSettings.episode_timeout_s`` (a batch: times its
  episodes);
- a worker whose process ends under an episode (its pipe closes, its sentinel fires: out of
  memory, a segfault, a kill) is reaped and its exit code becomes the attempt's reason;
- a worker past its deadline is killed (SIGKILL: a stalled native call ignores anything
  gentler) and the attempt fails with reason ``"timeout"``;
- a replaced worker is a fresh spawn on the same core; the episode's next attempt goes to
  the next free worker (see :mod:`~benchmarks.experiment.attempts`).

Worker ``i`` is pinned to core ``i mod cores`` of the parent's cores (when
``RunSettings.pin_cores``). On an interrupt (Ctrl-C) the workers are killed; finished
episodes are already on disk. Workers ignore SIGINT, so the parent alone decides, and a
worker whose parent is gone by any means (a ``kill``, SIGKILL, a crash) exits within a
second (:func:`_exit_with_parent`) rather than finish its task for nobody.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import multiprocessing
import multiprocessing.connection as mpc
import os
import signal
import threading
import time
import traceback
from collections.abc import Sequence
from typing import Any

from benchmarks.experiment.attempts import (
    TIMEOUT,
    Ledger,
    died,
    error_reason,
    start_budget,
    task_budget,
)
from benchmarks.experiment.batches import Task
from benchmarks.experiment.settings import RunSettings, worker_env

__all__ = ["run_pool"]


def _exit_with_parent(period_s: float = 1.0) -> None:
    """Exit this process once its parent is gone.

    Only SIGINT reaches the parent's ``except`` that kills the workers; a SIGTERM or a
    SIGKILL of the driver would leave them orphaned, each running its task (an in-graph
    batch: minutes) for a pipe nobody reads. A daemon thread notices the re-parenting.
    """
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(period_s)
            if os.getppid() != parent:
                os._exit(1)  # no cleanup: nothing of the task is worth keeping

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _serve(conn: Any, env: dict[str, str], settings: RunSettings, core: int | None) -> None:
    """A worker process's main loop: tasks in, ``begin`` and results (or errors) out."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _exit_with_parent()
    # The worker module is imported only now, after the environment is set.
    from benchmarks.experiment.worker import init_worker

    worker = init_worker(env, settings, "pool", core)
    conn.send(("ready", None))
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        try:
            worker.prepare(task)
            conn.send(("begin", None))
            conn.send(("row", worker.run(task)))
        except Exception as exc:
            conn.send(("error", (error_reason(exc), traceback.format_exc())))


@dataclasses.dataclass
class _Slot:
    """One worker process, its pipe, and the task it runs (None: idle)."""

    process: Any
    conn: Any
    task: Task | None = None
    deadline: float = math.inf
    ready: bool = False  # said "ready": started


class _Pool:
    def __init__(self, workers: int, settings: RunSettings, ledger: Ledger) -> None:
        from mpcbuilder.runtime import available_cpus

        self.ctx = multiprocessing.get_context("spawn")
        self.cores = available_cpus()
        self.env = worker_env()
        self.settings, self.ledger = settings, ledger
        self.timeout = settings.episode_timeout_s or math.inf
        self.queue: collections.deque[Task] = collections.deque()
        self.slots: list[_Slot | None] = [None] * workers

    def start(self, i: int) -> _Slot:
        parent, child = self.ctx.Pipe()
        core = self.cores[i % len(self.cores)]
        process = self.ctx.Process(
            target=_serve, args=(child, self.env, self.settings, core), name=f"episode-{i}"
        )
        process.start()
        child.close()  # the parent keeps only its end: EOF when the worker dies
        return _Slot(process, parent)

    def retire(self, i: int) -> None:
        """Kill (if still alive) and reap worker ``i``; its slot is free for a new one."""
        slot = self.slots[i]
        if slot is None:
            return
        if slot.process.is_alive():
            slot.process.kill()  # SIGKILL: a stalled native call may ignore anything gentler
        slot.process.join()
        slot.conn.close()
        self.slots[i] = None

    def fail(self, slot: _Slot, reason: str, text: str) -> None:
        task, slot.task = slot.task, None
        if self.ledger.failed(task, reason, text):
            self.queue.appendleft(task)  # its retry goes to the next free worker

    def assign(self) -> None:
        for i, slot in enumerate(self.slots):
            if not self.queue:
                return
            if slot is not None and slot.task is None and not slot.process.is_alive():
                self.retire(i)  # died while idle (killed from outside): no episode lost
                slot = None
            if slot is None:
                slot = self.slots[i] = self.start(i)
            if slot.task is None:
                task = self.queue.popleft()
                if slot.ready:
                    budget = task_budget(task, self.timeout)
                else:
                    budget = start_budget(self.timeout)
                slot.task, slot.deadline = task, time.monotonic() + budget
                self.ledger.start(task)
                try:
                    slot.conn.send(task)
                except OSError:
                    pass  # it died just now: collect() sees its sentinel and fails the attempt

    def collect(self, i: int) -> None:
        """Read what worker ``i`` sent; reap it if it died under its episode."""
        slot = self.slots[i]
        dead = False
        try:
            while slot.task is not None and slot.conn.poll():
                kind, payload = slot.conn.recv()
                budget = task_budget(slot.task, self.timeout)
                if kind == "ready":
                    slot.ready = True
                    slot.deadline = time.monotonic() + budget  # the setup's budget
                elif kind == "begin":
                    slot.deadline = time.monotonic() + budget  # the episode's own budget
                elif kind == "row":
                    task, slot.task = slot.task, None
                    self.ledger.finished(task, payload)
                else:
                    self.fail(slot, *payload)
        except (EOFError, OSError):
            dead = True
        if dead or not slot.process.is_alive():
            slot.process.join()
            if slot.task is not None:
                code = slot.process.exitcode
                self.fail(slot, died(code), f"the worker process ended with exit code {code}")
            self.retire(i)

    def run(self, todo: Sequence[Task]) -> None:
        self.queue.extend(todo)
        while True:
            self.assign()
            busy = [i for i, s in enumerate(self.slots) if s is not None and s.task is not None]
            if not busy:
                return
            wait_s = min(self.slots[i].deadline for i in busy) - time.monotonic()
            handles = [
                h for i in busy for h in (self.slots[i].conn, self.slots[i].process.sentinel)
            ]
            mpc.wait(handles, timeout=None if math.isinf(wait_s) else max(0.0, wait_s))
            for i in busy:
                self.collect(i)
            now = time.monotonic()
            for i in busy:
                slot = self.slots[i]
                if slot is not None and slot.task is not None and now >= slot.deadline:
                    limit = task_budget(slot.task, self.timeout)
                    self.retire(i)
                    self.fail(slot, TIMEOUT, f"no answer within {limit:g} s: killed")

    def close(self) -> None:
        for slot in self.slots:
            if slot is not None:
                try:
                    slot.conn.send(None)  # finish: the worker returns from its loop
                except OSError:
                    pass
        for i, slot in enumerate(self.slots):
            if slot is not None:
                slot.process.join(timeout=10)
                self.retire(i)


def run_pool(todo: Sequence[Task], workers: int, settings: RunSettings, ledger: Ledger) -> None:
    """Run ``todo`` on ``workers`` spawned worker processes, reporting to ``ledger``."""
    pool = _Pool(workers, settings, ledger)
    try:
        pool.run(todo)
    except BaseException:
        # Interrupted: finished episodes are on disk; kill what is running.
        for i in range(workers):
            pool.retire(i)
        raise
    pool.close()
