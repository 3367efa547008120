"""Per-episode accounting of planner decisions: latency, tokens, retries, failures, and
how the server behaved (replies read from prose, images it could not take)."""

from __future__ import annotations

import collections
from collections.abc import Mapping
from typing import Any

import numpy as np


class EpisodeStats:
    """Sums the ``info`` of each :class:`planner.base.Decision` over an episode.

    It reads the keys the LVLM planner writes: ``latency_s``, ``prompt_tokens``,
    ``completion_tokens``, ``retries``, ``failure`` (None or the failure kind),
    ``prose_reply`` (the command was read from prose although ``response_format`` was
    sent) and ``image_unsupported`` (the server refused the image; the planner went
    text-only). The last two are counted as ``prose_replies`` and ``image_unsupported``.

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
        self._cached_tokens = 0
        self._prose_replies = self._image_unsupported = 0

    def add(self, info: Mapping[str, Any]) -> None:
        """Account for one decision."""
        self._latency.append(float(info.get("latency_s", 0.0)))
        self._prompt_tokens += int(info.get("prompt_tokens", 0))
        self._completion_tokens += int(info.get("completion_tokens", 0))
        self._cached_tokens += int(info.get("cached_tokens", 0))
        self._retries += int(info.get("retries", 0))
        if info.get("failure"):
            self._failures[str(info["failure"])] += 1
        self._prose_replies += bool(info.get("prose_reply"))
        self._image_unsupported += bool(info.get("image_unsupported"))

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
            "cached_tokens": self._cached_tokens,
            "prose_replies": self._prose_replies,
            "image_unsupported": self._image_unsupported,
            "latency_s": latency,
        }
