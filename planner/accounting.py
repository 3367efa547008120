"""Per-episode accounting of planner decisions: latency, tokens, retries, failures."""

from __future__ import annotations

import collections
from collections.abc import Mapping
from typing import Any

import numpy as np


class EpisodeStats:
    """Sums the ``info`` of each :class:`planner.base.Decision` over an episode.

    It reads the keys the LVLM planner writes: ``latency_s``, ``prompt_tokens``,
    ``completion_tokens``, ``retries`` and ``failure`` (None or the failure kind).

    Example:
      >>> stats = EpisodeStats()
      >>> stats.add({"latency_s": 0.5, "prompt_tokens": 90, "retries": 1})
      >>> stats.add({"latency_s": 1.5, "failure": "timeout"})
      >>> s = stats.summary()
      >>> s["decisions"], s["fallbacks"], s["failures"], s["latency_s"]["mean"]
      (2, 1, {'timeout': 1}, 1.0)
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new episode)."""
        self._latency: list[float] = []
        self._failures: collections.Counter[str] = collections.Counter()
        self._prompt_tokens = self._completion_tokens = self._retries = 0

    def add(self, info: Mapping[str, Any]) -> None:
        """Account for one decision."""
        self._latency.append(float(info.get("latency_s", 0.0)))
        self._prompt_tokens += int(info.get("prompt_tokens", 0))
        self._completion_tokens += int(info.get("completion_tokens", 0))
        self._retries += int(info.get("retries", 0))
        if info.get("failure"):
            self._failures[str(info["failure"])] += 1

    def summary(self) -> dict[str, Any]:
        """A JSON-serialisable summary for the episode record."""
        lat = np.asarray(self._latency, dtype=float)
        latency = {"total": 0.0, "mean": 0.0, "p50": 0.0, "p95": 0.0, "max": 0.0}
        if lat.size:
            latency = {
                "total": float(lat.sum()),
                "mean": float(lat.mean()),
                "p50": float(np.percentile(lat, 50)),
                "p95": float(np.percentile(lat, 95)),
                "max": float(lat.max()),
            }
        return {
            "decisions": int(lat.size),
            "fallbacks": int(sum(self._failures.values())),
            "failures": dict(sorted(self._failures.items())),
            "retries": self._retries,
            "prompt_tokens": self._prompt_tokens,
            "completion_tokens": self._completion_tokens,
            "latency_s": latency,
        }
