"""The runner's units of work: one episode, or a batch of in-graph episodes run as one program.

A highway-env episode (``EpisodeSpec.engine == "highway-env"``) is one task. In-graph
episodes (``engine == "jax"``) of one condition and method share a builder and a planner, so
:func:`tasks` groups them into :class:`Batch` tasks of up to ``size`` seeds, each one
compiled program (:mod:`~benchmarks.experiment.batch_worker`). Both kinds go through the
same drivers (:mod:`~benchmarks.experiment.pool`, :mod:`~benchmarks.experiment.ray_driver`)
and the same :class:`~benchmarks.experiment.attempts.Ledger`: a batch is pinned to one core
like an episode, its attempt fails as a whole (a dead worker or a timeout takes every
episode of the program with it), and after its last attempt each of its episodes gets its
own failure record. Its time limits are the episode's times its episodes.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable, Sequence

from benchmarks.experiment.conditions import EpisodeSpec

__all__ = ["Batch", "Task", "check_in_graph", "describe", "episodes", "tasks"]


@dataclasses.dataclass(frozen=True)
class Batch:
    """In-graph episodes of one condition and method, run as one compiled program.

    Attributes:
      specs: the episodes (all ``engine == "jax"``, one :func:`group`); at least one.
    """

    specs: tuple[EpisodeSpec, ...]

    def __post_init__(self) -> None:
        if not self.specs:
            raise ValueError("a batch needs at least one episode")
        if len({group(s) for s in self.specs}) != 1:
            raise ValueError("a batch's episodes must share condition, method and settings")

    @property
    def key(self) -> str:
        """The batch's name in logs (its episodes keep their own keys in the JSONL)."""
        return f"batch:{self.specs[0].key}+{len(self.specs) - 1}"

    @property
    def method(self) -> str:
        return self.specs[0].method

    @property
    def condition(self) -> str:
        return self.specs[0].condition

    @property
    def seeds(self) -> list[int]:
        return [s.seed for s in self.specs]


#: What a driver hands a worker.
Task = EpisodeSpec | Batch


def episodes(task: Task) -> tuple[EpisodeSpec, ...]:
    """The episodes of ``task``."""
    return task.specs if isinstance(task, Batch) else (task,)


def describe(task: Task) -> str:
    """``task`` in a log line."""
    if isinstance(task, Batch):
        seeds = task.seeds
        span = f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}..{seeds[-1]}"
        return f"batch of {len(seeds)} {task.method} episodes, {span} ({task.condition})"
    return f"episode {task.method} seed {task.seed} ({task.condition})"


def group(spec: EpisodeSpec) -> str:
    """Episodes with equal groups can share one program: all but the seed agree."""
    return json.dumps(
        [spec.condition, spec.method, spec.builder, spec.planner, spec.max_steps, spec.scenario],
        sort_keys=True,
    )


def check_in_graph(specs: Iterable[EpisodeSpec]) -> None:
    """Raise ValueError for an in-graph spec the program cannot run."""
    for s in specs:
        if s.engine != "jax":
            continue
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


def tasks(specs: Sequence[EpisodeSpec], size: int) -> list[Task]:
    """``specs`` as tasks: each in-graph group in batches of ``size``, in order; the rest alone.

    The batches come first: they are the longest tasks, and starting them first keeps
    a pool busy at the end.
    """
    if size < 1:
        raise ValueError(f"a batch holds at least one episode, got {size}")
    groups: dict[str, list[EpisodeSpec]] = {}
    alone: list[Task] = []
    for spec in specs:
        if spec.engine == "jax":
            groups.setdefault(group(spec), []).append(spec)
        else:
            alone.append(spec)
    batched: list[Task] = [
        Batch(tuple(members[i : i + size]))
        for members in groups.values()
        for i in range(0, len(members), size)
    ]
    return batched + alone
