"""Run episodes in parallel (a process pool or Ray), one JSONL line each, resumable.

Both backends call the same function, :func:`run_spec`, on the same
:class:`~benchmarks.experiment.conditions.EpisodeSpec` values, in worker processes set up
the same way (:func:`worker_env`), so an episode's outcome does not depend on which backend
or which worker ran it; only the timing fields (:data:`NON_OUTCOME_FIELDS`) do.

Workers. JAX and highway-env are not fork-safe (JAX's runtime threads do not survive a
``fork``), so the pool uses the ``spawn`` start method and each worker builds its own
adapters and builders. A worker keeps them between episodes: a builder's compiled MPC
steps are reused by every later episode of that worker (and shared with the worker's other
builders of the same mode, see :class:`mpcbuilder.MPCBuilder`). Each builder is warmed up
once when the worker first needs it: by default every structure of the road
(:meth:`mpcbuilder.MPCBuilder.warmup`), or, for CI-sized runs, only the steady-state one,
the others compiling when an episode first meets them. Steps that compiled anyway are
left out of the latency percentiles and counted instead (``compilations``,
``compile_s``), so the percentiles are the steady-state controller latency whatever a
worker happened to run before. An XLA persistent compilation cache (``jax_cache_dir``,
:func:`mpcbuilder.enable_persistent_cache`) lets a worker load what another worker, or an
earlier run, already compiled.

Threads. Every worker is pinned to one core (:func:`mpcbuilder.runtime.use_cpus`) before its
first JAX computation, unless ``RunSettings.pin_cores`` is off. XLA:CPU sizes its thread
pool from the affinity, so a pinned worker runs its kernels on one thread: one worker per
core is the parallelism, a multi-threaded XLA in each would only oversubscribe the cores
(on the 2-core machine class a control step is also faster single-threaded, see
:mod:`mpcbuilder.runtime`), and a fixed thread count keeps the floating-point order —
hence the numbers — the same in a pool worker and in a Ray worker. Pool workers take
distinct cores in turn; a Ray worker takes core ``pid mod cores`` of its host (Ray does not
say which worker slot it is, so two may share a core: slower, never different). BLAS and
OpenMP thread counts are set to 1 as well (``OMP_NUM_THREADS`` and friends).

Resume. The parent process is the only writer of the JSONL: it appends one line per
finished episode and flushes it. A run first reads the file and skips every episode whose
key is already there, so an interrupted run picks up where it stopped, and a finished run
started again does nothing. A torn last line (killed mid-write) is ignored and rerun.
Resume assumes the library code did not change in between; every row carries a fingerprint
of the code (``code``), the report warns when the rows it reads disagree, and
:func:`run_experiment` counts the rows it reuses from other code (``ExperimentResult.stale``)
so the command line can say so before anyone reads a table of old numbers.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import hashlib
import json
import multiprocessing
import os
import socket
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.experiment.conditions import (
    METHOD_NAMES,
    EpisodeSpec,
    builder_key,
    make_adapter,
    make_builder,
    make_loop_config,
    make_planner,
    scenario_key,
)
from mpcbuilder.driving.envs.metrics import jsonable, latency_percentiles_ms

__all__ = [
    "NON_OUTCOME_FIELDS",
    "ExperimentResult",
    "RunSettings",
    "code_fingerprint",
    "comparable",
    "load_rows",
    "run_experiment",
    "run_spec",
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
        "condition",  # the label of whichever condition asked first (see conditions.py)
    }
)

#: Cost order for scheduling (longest first keeps the pool busy at the end).
_COST = {"mpcbuilder": 0, "direct": 1, "pid": 2}


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """What every worker needs besides the episode spec.

    Attributes:
      jax_cache_dir: XLA persistent compilation cache shared by the workers (None: off).
      code: fingerprint of the code the rows come from (:func:`code_fingerprint`).
      warmup: ``"full"``: a new builder compiles every structure of the road first
        (:meth:`mpcbuilder.MPCBuilder.warmup`, a few seconds per structure, about twelve);
        ``"minimal"``: only the steady-state one, the rest compile when an episode meets
        them (cheaper for a few short episodes). Outcomes are the same either way.
      pin_cores: pin each worker process to one core (see the module docstring).
    """

    jax_cache_dir: str | None = None
    code: str = ""
    warmup: str = "full"
    pin_cores: bool = True

    def __post_init__(self) -> None:
        if self.warmup not in ("full", "minimal"):
            raise ValueError(f"warmup must be 'full' or 'minimal', got {self.warmup!r}")


@dataclasses.dataclass
class ExperimentResult:
    """The outcome of :func:`run_experiment`.

    Attributes:
      rows: key -> JSONL row, for every requested episode that has one.
      ran: episodes run by this call (the others were found in the JSONL).
      failed: ``(spec, traceback text)`` of episodes that raised.
      wall_s: wall time of this call.
      backend: ``"pool"`` or ``"ray"``.
      workers: worker processes used (0 when nothing ran).
      stale: rows found in the JSONL whose code fingerprint is not ``settings.code``
        (reused as they are; 0 when ``settings.code`` is empty).
    """

    rows: dict[str, dict[str, Any]]
    ran: int
    failed: list[tuple[EpisodeSpec, str]]
    wall_s: float
    backend: str
    workers: int
    stale: int = 0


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


# -- inside a worker -------------------------------------------------------------------------


def _free_road() -> Any:
    from mpcbuilder.driving.scene import Observation

    return Observation(
        0.0, ego=(0.0, 4.0, 0.0, 25.0), vehicles=np.zeros((0, 4)), lane_centers=(0.0, 4.0, 8.0)
    )


class _Worker:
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
        self.ident = {"pid": os.getpid(), "host": socket.gethostname(), "cores": self.cores}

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

    def run(self, spec: EpisodeSpec) -> dict[str, Any]:
        from mpcbuilder.driving.envs.episode import run_episode
        from mpcbuilder.driving.envs.metrics import summarize

        adapter, builder, setup_s = self.resources(spec)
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
        summary = summarize(log, lanes, n_steps)
        latency = np.asarray(log.latency_s, dtype=np.float64)
        compiled = np.zeros(latency.size, bool)
        if counts:
            compiled = np.diff(np.asarray([start, *counts])) > 0
        lc = [
            d
            for d in log.decisions
            if d.command in ("LANE_LEFT", "LANE_RIGHT") and not d.fallback and not d.continues
        ]
        row: dict[str, Any] = {
            "key": spec.key,
            "condition": spec.condition,
            "method_name": METHOD_NAMES[spec.method],
            **summary,
            "seed": spec.seed,
            "method": spec.method,
            "max_steps": spec.max_steps,
            "n_steps": n_steps,
            "dt": log.dt,
            "planner": spec.planner,
            "builder": spec.builder,
            "reckless_decisions": sum(bool(d.info.get("ignored_gap")) for d in lc),
            "builder_stats": dict(log.builder_stats),
            "planner_stats": planner_stats,
            # Timing (NON_OUTCOME_FIELDS): compile steps are excluded from the percentiles.
            "controller_latency_ms": latency_percentiles_ms(latency[~compiled]),
            "compilations": int(compiled.sum()),
            "compile_s": float(latency[compiled].sum()),
            "setup_s": setup_s,
            "worker": self.ident,
            "backend": self.backend,
            "code": self.settings.code,
        }
        return jsonable(row)


_WORKER: _Worker | None = None


def _init_worker(env: dict[str, str], settings: RunSettings, backend: str, cores: Any) -> None:
    """Pool initializer: set the environment *before* JAX is imported, take a core, set up.

    ``cores`` is ``(the parent's cores, a shared counter)``: worker ``i`` takes core
    ``i mod len(cores)``.
    """
    global _WORKER
    os.environ.update(env)
    available, counter = cores
    with counter.get_lock():
        index = counter.value
        counter.value += 1
    _WORKER = _Worker(settings, backend, available[index % len(available)])


def run_spec(spec: EpisodeSpec, settings: RunSettings, backend: str = "pool") -> dict[str, Any]:
    """Run one episode in this process (the unit of work of both backends).

    The process's worker state (adapters, compiled builders) is created on first use and
    reused by later calls.

    Returns:
      The episode's JSONL row.
    """
    global _WORKER
    if _WORKER is None:
        _WORKER = _Worker(settings, backend)
    return _WORKER.run(spec)


def _ray_episode(spec: EpisodeSpec, settings: RunSettings) -> dict[str, Any]:
    # Ray reuses its worker processes between tasks, so _WORKER persists like a pool's.
    return run_spec(spec, settings, backend="ray")


# -- the parent ------------------------------------------------------------------------------


def load_rows(path: str | Path) -> dict[str, dict[str, Any]]:
    """Rows of a JSONL file by key (the first row of a key wins; torn lines are skipped)."""
    rows: dict[str, dict[str, Any]] = {}
    path = Path(path)
    if not path.exists():
        return rows
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(row, dict) and "key" in row:
            rows.setdefault(row["key"], row)
    return rows


def comparable(row: dict[str, Any]) -> dict[str, Any]:
    """``row`` without :data:`NON_OUTCOME_FIELDS` (what must agree between backends)."""
    return {k: v for k, v in row.items() if k not in NON_OUTCOME_FIELDS}


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def run_experiment(
    specs: Sequence[EpisodeSpec],
    jsonl: str | Path,
    *,
    workers: int | None = None,
    ray_address: str | None = None,
    settings: RunSettings | None = None,
    progress: bool = True,
) -> ExperimentResult:
    """Run every episode of ``specs`` that ``jsonl`` does not hold yet, appending its row.

    Args:
      specs: the episodes (duplicate keys run once).
      jsonl: the per-episode results file (created if missing).
      workers: pool size (default: the machine's cores), or Ray's CPU count for a local
        Ray instance.
      ray_address: None: a process pool; ``"local"``: a local Ray instance (or the one
        already initialised in this process); ``"auto"`` or an address: that Ray cluster
        (the repository is shipped as the tasks' working directory).
      settings: worker settings (default: no compilation cache).
      progress: show a progress bar across episodes.

    Returns:
      The rows of all requested episodes and what this call did.
    """
    t0 = time.perf_counter()
    settings = settings if settings is not None else RunSettings()
    jsonl = Path(jsonl)
    jsonl.parent.mkdir(parents=True, exist_ok=True)
    unique: dict[str, EpisodeSpec] = {}
    for spec in specs:
        unique.setdefault(spec.key, spec)
    done = load_rows(jsonl)
    stale = sum(
        1 for k in unique if settings.code and k in done and done[k].get("code") != settings.code
    )
    todo = sorted(
        (s for k, s in unique.items() if k not in done), key=lambda s: _COST[s.method]
    )  # stable: conditions and seeds keep their order within a method
    backend = "pool" if ray_address is None else "ray"
    n_workers = max(1, workers if workers is not None else default_workers())
    n_workers = min(n_workers, len(todo)) if todo else 0
    failed: list[tuple[EpisodeSpec, str]] = []
    if todo:
        from tqdm import tqdm

        with (
            _Appender(jsonl) as out,
            tqdm(
                total=len(todo), desc="episodes", unit="ep", disable=not progress, file=sys.stderr
            ) as bar,
        ):

            def on_row(row: dict[str, Any]) -> None:
                out.write(row)
                done[row["key"]] = row
                bar.set_postfix_str(
                    f"{row['method']} seed {row['seed']}: " + ("ok" if row["success"] else "FAIL"),
                    refresh=False,
                )
                bar.update()

            def on_error(spec: EpisodeSpec, text: str) -> None:
                failed.append((spec, text))
                bar.write(
                    f"episode {spec.method} seed {spec.seed} ({spec.condition}) failed:\n{text}"
                )
                bar.update()

            if backend == "pool":
                _run_pool(todo, n_workers, settings, on_row, on_error)
            else:
                _run_ray(todo, ray_address, n_workers, settings, on_row, on_error)
    rows = {k: done[k] for k in unique if k in done}
    return ExperimentResult(
        rows=rows,
        ran=len(todo) - len(failed),
        failed=failed,
        wall_s=time.perf_counter() - t0,
        backend=backend,
        workers=n_workers,
        stale=stale,
    )


class _Appender:
    """Appends rows to the JSONL, one flushed line each (the parent is the only writer)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __enter__(self) -> _Appender:
        torn = self.path.exists() and self.path.stat().st_size > 0
        if torn:
            with open(self.path, "rb") as f:
                f.seek(-1, os.SEEK_END)
                torn = f.read(1) != b"\n"
        self.file = open(self.path, "a")  # noqa: SIM115 (closed in __exit__)
        if torn:
            self.file.write("\n")  # end a line torn by a kill, so the next row stands alone
        return self

    def write(self, row: dict[str, Any]) -> None:
        self.file.write(json.dumps(row, sort_keys=True, allow_nan=False) + "\n")
        self.file.flush()

    def __exit__(self, *exc: object) -> None:
        self.file.close()


def _run_pool(
    todo: list[EpisodeSpec],
    workers: int,
    settings: RunSettings,
    on_row: Callable[[dict[str, Any]], None],
    on_error: Callable[[EpisodeSpec, str], None],
) -> None:
    ctx = multiprocessing.get_context("spawn")
    # One core per worker, in turn (a worker the pool replaces takes the next one).
    from mpcbuilder.runtime import available_cpus

    cores = (available_cpus(), ctx.Value("i", 0))
    pool = cf.ProcessPoolExecutor(
        max_workers=workers,
        mp_context=ctx,
        initializer=_init_worker,
        initargs=(worker_env(), settings, "pool", cores),
    )
    try:
        futures = {pool.submit(run_spec, spec, settings, "pool"): spec for spec in todo}
        for fut in cf.as_completed(futures):
            spec = futures[fut]
            try:
                on_row(fut.result())
            except cf.process.BrokenProcessPool:
                raise
            except Exception:
                on_error(spec, traceback.format_exc())
    except BaseException:
        # Interrupted: finished rows are on disk; drop what has not started.
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _run_ray(
    todo: list[EpisodeSpec],
    address: str | None,
    workers: int,
    settings: RunSettings,
    on_row: Callable[[dict[str, Any]], None],
    on_error: Callable[[EpisodeSpec, str], None],
) -> None:
    import ray

    env = worker_env()
    started = False
    if not ray.is_initialized():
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
        started = True
    if address in (None, "local"):
        # Local workers start in Ray's own directory: point them at this checkout.
        env["PYTHONPATH"] = os.pathsep.join(
            [str(REPO_ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]
        )
    task = ray.remote(_ray_episode).options(
        num_cpus=1, max_retries=0, runtime_env={"env_vars": env}
    )
    try:
        pending = {task.remote(spec, settings): spec for spec in todo}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                spec = pending.pop(ref)
                try:
                    on_row(ray.get(ref))
                except Exception:
                    on_error(spec, traceback.format_exc())
    finally:
        if started:
            ray.shutdown()
