"""What every worker is told besides the episode: :class:`RunSettings` and its environment.

Both backends start their workers from the same :class:`RunSettings` and the same
environment variables (:func:`worker_env`), so an episode's outcome does not depend on
which backend or which worker ran it; only the fields of :data:`NON_OUTCOME_FIELDS` do.

Threads. Every worker is pinned to one core (:func:`mpcbuilder.runtime.use_cpus`) before its
first JAX computation, unless ``RunSettings.pin_cores`` is off. XLA:CPU sizes its thread
pool from the affinity, so a pinned worker runs its kernels on one thread: one worker per
core is the parallelism, a multi-threaded XLA in each would only oversubscribe the cores
(on the 2-core machine class a control step is also faster single-threaded, see
:mod:`mpcbuilder.runtime`), and a fixed thread count keeps the floating-point order —
hence the numbers — the same in a pool worker and in a Ray worker. BLAS and OpenMP thread
counts are set to 1 as well (``OMP_NUM_THREADS`` and friends).

Code. Every row carries a fingerprint of the sources its outcome depends on
(:func:`code_fingerprint`), so a resumed run and the report can tell rows of other code.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__all__ = [
    "NON_OUTCOME_FIELDS",
    "REPO_ROOT",
    "RunSettings",
    "code_fingerprint",
    "comparable",
    "default_workers",
    "worker_env",
]

REPO_ROOT = Path(__file__).resolve().parents[2]

#: Row fields that describe how and where an episode ran, not what happened in it; they
#: legitimately differ between backends, workers and machines.
NON_OUTCOME_FIELDS = frozenset(
    {
        "wall_s",
        "controller_latency_ms",
        "planner_latency_ms",
        "planner_stats",  # latency and retries of a live LLM
        "menu_latency_ms",
        "compilations",
        "compile_s",
        "setup_s",
        "worker",
        "backend",
        "code",
        "attempts",  # a retried episode (its worker died or hung) has the same outcome
        "condition",  # the label of whichever condition asked first (see conditions.py)
    }
)


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """What every worker needs besides the episode spec, and how long it may take.

    Attributes:
      jax_cache_dir: XLA persistent compilation cache shared by the workers (None: off).
      code: fingerprint of the code the rows come from (:func:`code_fingerprint`).
      warmup: ``"full"``: a new builder compiles every structure of the road first
        (:meth:`mpcbuilder.MPCBuilder.warmup`, a few seconds per structure, about twelve);
        ``"minimal"``: only the steady-state one, the rest compile when an episode meets
        them (cheaper for a few short episodes). Outcomes are the same either way.
      pin_cores: pin each worker process to one core (see the module docstring).
      episode_timeout_s: how long one attempt may take, in seconds (None: no limit). It
        applies twice per attempt, to each phase on its own: the setup (starting the
        worker, building and warming up its adapter and builder, which a worker does once
        per builder) and the episode itself. A phase past it has its worker killed and
        replaced; the attempt fails with reason ``"timeout"``.
      attempts: how many times an episode is tried before it is recorded as failed
        (the default 2: one retry). Every failure kind counts: a worker that died, a
        timeout, an exception.
      episode_hook: **for tests and fault injection only**: ``"module:function"`` run in
        the worker instead of the real episode, as ``function(spec)`` returning the row's
        outcome fields (see :mod:`benchmarks.experiment.faults`). None: the real episode.
    """

    jax_cache_dir: str | None = None
    code: str = ""
    warmup: str = "full"
    pin_cores: bool = True
    episode_timeout_s: float | None = None
    attempts: int = 2
    episode_hook: str | None = None

    def __post_init__(self) -> None:
        if self.warmup not in ("full", "minimal"):
            raise ValueError(f"warmup must be 'full' or 'minimal', got {self.warmup!r}")
        if self.episode_timeout_s is not None and not self.episode_timeout_s > 0:
            raise ValueError(f"episode_timeout_s must be > 0, got {self.episode_timeout_s}")
        if self.attempts < 1:
            raise ValueError(f"attempts must be >= 1, got {self.attempts}")
        if self.episode_hook is not None and ":" not in self.episode_hook:
            raise ValueError(f"episode_hook must be 'module:function', got {self.episode_hook!r}")


def worker_env() -> dict[str, str]:
    """Environment variables of every worker (both backends): see the module docstring."""
    env = {
        "XLA_FLAGS": os.environ.get("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false"),
        # N processes on one accelerator would fight over its memory; the MPPI step is
        # latency-bound and small, so the experiment runs on CPU unless told otherwise.
        "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "cpu"),
    }
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = os.environ.get(var, "1")
    return env


def code_fingerprint(roots: Iterable[Path] | None = None) -> str:
    """A short hash of the sources an episode's outcome depends on."""
    if roots is None:
        roots = [REPO_ROOT / d for d in ("mpcbuilder", "planner", "benchmarks/experiment")]
    h = hashlib.sha256()
    for root in roots:
        for path in sorted(Path(root).rglob("*")):
            if path.is_file() and path.suffix in (".py", ".txt", ".md", ".json", ".j2", ""):
                if "__pycache__" in path.parts:
                    continue
                h.update(str(path.relative_to(REPO_ROOT)).encode())
                h.update(path.read_bytes())
    return h.hexdigest()[:12]


def comparable(row: dict[str, Any]) -> dict[str, Any]:
    """``row`` without :data:`NON_OUTCOME_FIELDS` (what must agree between backends)."""
    return {k: v for k, v in row.items() if k not in NON_OUTCOME_FIELDS}


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)
