"""The batched tests' real highway-env scenes: a drive read at chosen steps."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any


def snapshots(
    config: Any, seeds: Sequence[int], steps: Sequence[int], action: tuple[float, float]
) -> Iterator[tuple[Any, Any]]:
    """``(adapter, obs)`` at each of ``steps`` of each seed's drive under the fixed
    ``action`` (``(a, delta)``), until the episode ends; the adapter is closed after."""
    from mpcbuilder.driving.envs.highway import HighwayAdapter

    adapter = HighwayAdapter(config)
    try:
        for seed in seeds:
            obs = adapter.reset(seed=seed)
            for k in range(max(steps) + 1):
                if k in steps:
                    yield adapter, obs
                if adapter.done:
                    break
                obs, _ = adapter.step(*action)
    finally:
        adapter.close()
