"""Shared fixtures of the batched tests: real highway-env scenes read by both sides."""

from __future__ import annotations

import pytest

jax = pytest.importorskip("jax")

from mpcbuilder.driving.batched import observe  # noqa: E402
from tests.batched.drives import snapshots  # noqa: E402

# (config, seeds, snapshot steps, the ego's constant action) of the drives sampled
DRIVES = (({}, (0, 1), (0, 10, 20), (1.5, 0.0)), ({"density": 1.0}, (3,), (5, 15), (0.0, 0.02)))
SLOTS = 48  # one shape for every scene (the congested scenario has 41 vehicles)


@pytest.fixture(scope="session")  # both test modules read the same drives
def scenes():
    """``(obs, perceived)`` pairs: the host's observation and the float64 JAX one."""
    pytest.importorskip("highway_env")
    from mpcbuilder.driving.envs.highway import HighwayConfig
    from mpcbuilder.driving.traffic import scene_from_env

    out = []
    for kwargs, seeds, steps, action in DRIVES:
        config = HighwayConfig(**kwargs)
        for adapter, obs in snapshots(config, seeds, steps, action):
            with jax.enable_x64(True):
                scene, road = scene_from_env(adapter.unwrapped, slots=SLOTS)
                p = observe(scene, road, config.perception_range)
            out.append((obs, p))
    return out
