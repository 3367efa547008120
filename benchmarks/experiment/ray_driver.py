"""The Ray driver: one Ray actor per CPU of the cluster, replaced when it dies or hangs.

The same design as the process pool (:mod:`~benchmarks.experiment.pool`), with actors for
processes: each actor is a worker process holding its adapters and compiled builders
between episodes (:class:`~benchmarks.experiment.worker.Worker`), and the driver hands it
one task at a time (an episode or a batch, :mod:`~benchmarks.experiment.batches`), in two
calls (``prepare``, then ``run``), each waited for with ``ray.wait(timeout=...)`` against
``RunSettings.episode_timeout_s``, times a batch's episodes (a new actor first
answers ``ready``, with the start's own limit,
:data:`~benchmarks.experiment.attempts.WORKER_START_S`):

- an actor whose process dies under a call (out of memory, a segfault, a kill) surfaces as
  ``RayActorError`` from ``ray.get``: the attempt fails with ``"worker died (...)"`` and a
  new actor takes its place;
- a call past its deadline: the actor is killed (``ray.kill``, the actor counterpart of
  ``ray.cancel(force=True)``, which Ray does not offer for actor calls) and replaced; the
  attempt fails with ``"timeout"``;
- an exception in the episode surfaces as ``RayTaskError``: the actor lives on.

Actors never outnumber the cluster's CPUs (one CPU each), so a call never waits for a CPU
while its deadline runs. Ray's own retries are off (``max_restarts=0``,
``max_task_retries=0``): the retry policy is :mod:`~benchmarks.experiment.attempts`'s.
"""

from __future__ import annotations

import collections
import math
import os
import time
import warnings
from collections.abc import Sequence
from typing import Any

from benchmarks.experiment.attempts import (
    TIMEOUT,
    Ledger,
    error_reason,
    start_budget,
    task_budget,
)
from benchmarks.experiment.batches import Task
from benchmarks.experiment.settings import REPO_ROOT, RunSettings, worker_env

__all__ = ["RayWorker", "run_ray"]


class RayWorker:
    """The body of one Ray actor: a :class:`~benchmarks.experiment.worker.Worker`."""

    def __init__(self, settings: RunSettings) -> None:
        # The environment came with the actor's runtime_env, before any import of JAX.
        from benchmarks.experiment.worker import Worker

        self.worker = Worker(settings, "ray")

    def ready(self) -> int:
        return os.getpid()

    def prepare(self, task: Task) -> None:
        self.worker.prepare(task)

    def run(self, task: Task) -> Any:
        return self.worker.run(task)


def _init(address: str | None, workers: int | None) -> bool:
    """Start or join Ray unless this process already has; True when this call started it."""
    import ray

    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {"include_dashboard": False}
    if address in (None, "local"):
        kwargs["num_cpus"] = workers
    else:
        kwargs["address"] = address
        # A cluster's nodes do not have this checkout: ship it (results and caches
        # excluded). The library's dependencies must be installed there.
        kwargs["runtime_env"] = {
            "working_dir": str(REPO_ROOT),
            "excludes": [".git", "runs", "out", "**/__pycache__", "*.jsonl", "*.egg-info"],
        }
    with warnings.catch_warnings():
        # JAX (imported here for the planner's defaults) warns on any fork; Ray starts
        # its daemons with fork + exec, which carries no JAX state over.
        warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
        ray.init(**kwargs)
    return True


def run_ray(
    todo: Sequence[Task],
    address: str | None,
    workers: int | None,
    settings: RunSettings,
    ledger: Ledger,
) -> int:
    """Run ``todo`` as calls of Ray actors, reporting to ``ledger``.

    Args:
      address: ``None`` or ``"local"``: a local Ray instance (or the one this process has
        already initialised); ``"auto"`` or an address: that cluster.
      workers: actors (default, and at most: the cluster's CPUs).

    Returns:
      The number of actors used.
    """
    import ray
    from ray.exceptions import GetTimeoutError, RayActorError, RayTaskError

    started = _init(address, workers)
    env = worker_env()
    if address in (None, "local"):
        # Local workers start in Ray's own directory: point them at this checkout.
        env["PYTHONPATH"] = os.pathsep.join(
            [str(REPO_ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]
        )
    cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
    n = max(1, min(workers or cpus, cpus, len(todo)))
    actor_class = ray.remote(RayWorker).options(
        num_cpus=1, max_restarts=0, max_task_retries=0, runtime_env={"env_vars": env}
    )
    timeout = settings.episode_timeout_s or math.inf
    queue = collections.deque(todo)
    actors: list[Any] = [None] * n
    pending: dict[Any, tuple[int, Task, str, float]] = {}  # ref -> slot, task, phase

    def deadline(task: Task) -> float:
        return time.monotonic() + task_budget(task, timeout)

    def replace(i: int) -> None:
        if actors[i] is not None:
            ray.kill(actors[i], no_restart=True)
        actors[i] = None

    def fail(task: Task, reason: str, text: str) -> None:
        if ledger.failed(task, reason, text):
            queue.appendleft(task)

    try:
        while True:
            idle = set(range(n)) - {i for i, *_ in pending.values()}
            for i in sorted(idle):
                if not queue:
                    break
                task = queue.popleft()
                ledger.start(task)
                if actors[i] is None:
                    actors[i] = actor_class.remote(settings)
                    ref = actors[i].ready.remote()
                    pending[ref] = (i, task, "start", time.monotonic() + start_budget(timeout))
                else:
                    ref = actors[i].prepare.remote(task)
                    pending[ref] = (i, task, "setup", deadline(task))
            if not pending:
                break
            wait_s = min(d for *_, d in pending.values()) - time.monotonic()
            ready, _ = ray.wait(
                list(pending),
                num_returns=1,
                timeout=None if math.isinf(wait_s) else max(0.0, wait_s),
            )
            for ref in ready:
                i, task, phase, _ = pending.pop(ref)
                try:
                    value = ray.get(ref, timeout=60)
                except RayTaskError as exc:  # the episode raised; the actor lives on
                    cause = getattr(exc, "cause", None) or exc
                    fail(task, error_reason(cause), str(exc))
                except (RayActorError, GetTimeoutError) as exc:
                    replace(i)
                    fail(task, f"worker died ({type(exc).__name__})", str(exc))
                else:
                    if phase == "start":
                        ref = actors[i].prepare.remote(task)
                        pending[ref] = (i, task, "setup", deadline(task))
                    elif phase == "setup":
                        ref = actors[i].run.remote(task)
                        pending[ref] = (i, task, "episode", deadline(task))
                    else:
                        ledger.finished(task, value)
            now = time.monotonic()
            for ref, (i, task, _phase, due) in list(pending.items()):
                if now >= due:
                    del pending[ref]
                    replace(i)
                    limit = task_budget(task, timeout)
                    fail(task, TIMEOUT, f"no answer within {limit:g} s: actor killed")
    finally:
        for i in range(n):
            if actors[i] is not None:
                ray.kill(actors[i], no_restart=True)
        if started:
            ray.shutdown()
    return n
