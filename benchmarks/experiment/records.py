"""The JSONL file: one line per finished episode, one per failed episode, read back on resume.

The parent process is the only writer: it appends one line per episode as soon as the
episode is over and flushes it (:class:`Appender`), so a kill loses at most the episodes
still running. Two kinds of line:

- a **row**: a finished episode, with every metric (the report's input);
- a **failure record** (``"failed": true``): an episode that failed every attempt, with its
  ``seed``, ``method``, ``condition``, ``reason`` (``"timeout"``, ``"worker died (signal
  SIGKILL)"``, ``"error: ValueError: ..."``), ``attempts``, the reason of each attempt and
  the last traceback (:func:`failure_record`).

Reading (:func:`load_records`): per key, the first row wins; a failure record counts only
while the key has no row (a later ``--retry-failed`` run that finishes the episode appends
a row, which supersedes it; of several failure records the last one is kept). A torn last
line (killed mid-write) is skipped, so that episode runs again. Files written before
failure records existed hold rows only and load as they are.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

from benchmarks.experiment.conditions import METHOD_NAMES, EpisodeSpec

__all__ = ["Appender", "Records", "failure_record", "is_failure", "load_records", "load_rows"]


@dataclasses.dataclass
class Records:
    """What a JSONL file holds: ``rows`` (finished) and ``failures``, each by key."""

    rows: dict[str, dict[str, Any]]
    failures: dict[str, dict[str, Any]]


def is_failure(record: dict[str, Any]) -> bool:
    """Whether a JSONL line is a failure record (not a finished episode's row)."""
    return record.get("failed") is True


def load_records(path: str | Path) -> Records:
    """Rows and failure records of a JSONL file by key (see the module docstring)."""
    rows: dict[str, dict[str, Any]] = {}
    failures: dict[str, dict[str, Any]] = {}
    path = Path(path)
    if not path.exists():
        return Records(rows, failures)
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if not isinstance(record, dict) or "key" not in record:
            continue
        if is_failure(record):
            failures[record["key"]] = record
        else:
            rows.setdefault(record["key"], record)
    for key in rows:
        failures.pop(key, None)
    return Records(rows, failures)


def load_rows(path: str | Path) -> dict[str, dict[str, Any]]:
    """Rows of finished episodes by key (the first row of a key wins; torn lines and
    failure records are skipped)."""
    return load_records(path).rows


def failure_record(
    spec: EpisodeSpec,
    reasons: list[str],
    text: str,
    *,
    wall_s: float,
    backend: str,
    code: str,
) -> dict[str, Any]:
    """The JSONL line of an episode that failed every attempt.

    Args:
      spec: the episode.
      reasons: the reason of each attempt, in order (the last one is the record's).
      text: the last attempt's traceback or message.
      wall_s: wall time of all attempts together.
      backend: ``"pool"`` or ``"ray"``.
      code: the code fingerprint.
    """
    return {
        "key": spec.key,
        "failed": True,
        "reason": reasons[-1],
        "attempts": len(reasons),
        "attempt_reasons": list(reasons),
        "traceback": text,
        "seed": spec.seed,
        "method": spec.method,
        "method_name": METHOD_NAMES[spec.method],
        "condition": spec.condition,
        "max_steps": spec.max_steps,
        "planner": spec.planner,
        "builder": spec.builder,
        "wall_s": wall_s,
        "backend": backend,
        "code": code,
    }


class Appender:
    """Appends records to the JSONL, one flushed line each (the parent is the only writer)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __enter__(self) -> Appender:
        torn = self.path.exists() and self.path.stat().st_size > 0
        if torn:
            with open(self.path, "rb") as f:
                f.seek(-1, os.SEEK_END)
                torn = f.read(1) != b"\n"
        self.file = open(self.path, "a")  # noqa: SIM115 (closed in __exit__)
        if torn:
            self.file.write("\n")  # end a line torn by a kill, so the next row stands alone
        return self

    def write(self, record: dict[str, Any]) -> None:
        self.file.write(json.dumps(record, sort_keys=True, allow_nan=False) + "\n")
        self.file.flush()

    def __exit__(self, *exc: object) -> None:
        self.file.close()
