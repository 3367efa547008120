"""The process-pool driver: spawned workers, one episode each at a time, replaced when they die.

Not :class:`concurrent.futures.ProcessPoolExecutor`: when one of its workers dies, every
pending future fails with ``BrokenProcessPool`` and nothing says whose episode killed it,
and it cannot stop one task that hangs. Here each worker is a spawned process of its own
with a pipe to the parent, and the parent hands it one episode at a time, so it always
knows which episode a worker is running and since when:

- a new worker says ``ready`` once started (a start has its own limit,
  :data:`~benchmarks.experiment.attempts.WORKER_START_S`); the worker answers ``begin``
  when the episode's setup is done and then the row (or the exception's text); the setup
  and the episode each have ``RunSettings.episode_timeout_s``;
- a worker whose process ends under an episode (its pipe closes, its sentinel fires: out of
  memory, a segfault, a kill) is reaped and its exit code becomes the attempt's reason;
- a worker past its deadline is killed (SIGKILL: a stalled native call ignores anything
  gentler) and the attempt fails with reason ``"timeout"``;
- a replaced worker is a fresh spawn on the same core; the episode's next attempt goes to
  the next free worker (see :mod:`~benchmarks.experiment.attempts`).

Worker ``i`` is pinned to core ``i mod cores`` of the parent's cores (when
``RunSettings.pin_cores``). On an interrupt (Ctrl-C) the workers are killed; finished
episodes are already on disk. Workers ignore SIGINT, so the parent alone decides.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import multiprocessing
import multiprocessing.connection as mpc
import signal
import time
import traceback
from collections.abc import Sequence
from typing import Any

from benchmarks.experiment.attempts import TIMEOUT, Ledger, died, error_reason, start_budget
from benchmarks.experiment.conditions import EpisodeSpec
from benchmarks.experiment.settings import RunSettings, worker_env

__all__ = ["run_pool"]


def _serve(conn: Any, env: dict[str, str], settings: RunSettings, core: int | None) -> None:
    """A worker process's main loop: episodes in, ``begin`` and rows (or errors) out."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # The worker module is imported only now, after the environment is set.
    from benchmarks.experiment.worker import init_worker

    worker = init_worker(env, settings, "pool", core)
    conn.send(("ready", None))
    while True:
        try:
            spec = conn.recv()
        except (EOFError, OSError):
            return
        if spec is None:
            return
        try:
            worker.prepare(spec)
            conn.send(("begin", None))
            conn.send(("row", worker.run(spec)))
        except Exception as exc:
            conn.send(("error", (error_reason(exc), traceback.format_exc())))


@dataclasses.dataclass
class _Slot:
    """One worker process, its pipe, and the episode it runs (None: idle)."""

    process: Any
    conn: Any
    spec: EpisodeSpec | None = None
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
        self.queue: collections.deque[EpisodeSpec] = collections.deque()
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
        spec, slot.spec = slot.spec, None
        if self.ledger.failed(spec, reason, text):
            self.queue.appendleft(spec)  # its retry goes to the next free worker

    def assign(self) -> None:
        for i, slot in enumerate(self.slots):
            if not self.queue:
                return
            if slot is not None and slot.spec is None and not slot.process.is_alive():
                self.retire(i)  # died while idle (killed from outside): no episode lost
                slot = None
            if slot is None:
                slot = self.slots[i] = self.start(i)
            if slot.spec is None:
                spec = self.queue.popleft()
                budget = self.timeout if slot.ready else start_budget(self.timeout)
                slot.spec, slot.deadline = spec, time.monotonic() + budget
                self.ledger.start(spec)
                try:
                    slot.conn.send(spec)
                except OSError:
                    pass  # it died just now: collect() sees its sentinel and fails the attempt

    def collect(self, i: int) -> None:
        """Read what worker ``i`` sent; reap it if it died under its episode."""
        slot = self.slots[i]
        dead = False
        try:
            while slot.spec is not None and slot.conn.poll():
                kind, payload = slot.conn.recv()
                if kind == "ready":
                    slot.ready = True
                    slot.deadline = time.monotonic() + self.timeout  # the setup's budget
                elif kind == "begin":
                    slot.deadline = time.monotonic() + self.timeout  # the episode's own budget
                elif kind == "row":
                    spec, slot.spec = slot.spec, None
                    self.ledger.finished(spec, payload)
                else:
                    self.fail(slot, *payload)
        except (EOFError, OSError):
            dead = True
        if dead or not slot.process.is_alive():
            slot.process.join()
            if slot.spec is not None:
                code = slot.process.exitcode
                self.fail(slot, died(code), f"the worker process ended with exit code {code}")
            self.retire(i)

    def run(self, todo: Sequence[EpisodeSpec]) -> None:
        self.queue.extend(todo)
        while True:
            self.assign()
            busy = [i for i, s in enumerate(self.slots) if s is not None and s.spec is not None]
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
                if slot is not None and slot.spec is not None and now >= slot.deadline:
                    self.retire(i)
                    self.fail(slot, TIMEOUT, f"no answer within {self.timeout:g} s: killed")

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


def run_pool(
    todo: Sequence[EpisodeSpec], workers: int, settings: RunSettings, ledger: Ledger
) -> None:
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
