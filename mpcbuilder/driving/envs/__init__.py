"""Simulation environments for mpcbuilder's closed loop.

:mod:`mpcbuilder.driving.envs.gaps` (plain NumPy) is imported eagerly; the highway-env adapter
(:mod:`mpcbuilder.driving.envs.highway`, needs the ``highway`` extra) is imported on first use, so
``import mpcbuilder.driving.envs`` works without gymnasium.

Importing this package registers the paper's scenario with gymnasium (when gymnasium is
installed) as :data:`ENV_ID`, ``"mpcbuilder/highway-congested-v0"``
(:mod:`~mpcbuilder.driving.envs.registration`):

    >>> import gymnasium
    >>> ENV_ID in gymnasium.registry
    True
"""

from __future__ import annotations

import importlib
from typing import Any

from mpcbuilder.driving.envs.gaps import (
    SAFE_LANE_CHANGE_GAP,
    LaneGaps,
    lane_gaps,
    lane_members,
    nearest_centre_gaps,
    target_lane,
    unsafe_at_decision,
)
from mpcbuilder.driving.envs.registration import ENV_ID, register

_HIGHWAY = ("HighwayAdapter", "HighwayConfig", "PixelTransform", "StepInfo", "TrafficAroundEgoEnv")

__all__ = [
    "ENV_ID",
    "SAFE_LANE_CHANGE_GAP",
    "LaneGaps",
    "lane_gaps",
    "lane_members",
    "nearest_centre_gaps",
    "target_lane",
    "unsafe_at_decision",
    *_HIGHWAY,
]

register()


def __getattr__(name: str) -> Any:
    if name in _HIGHWAY:
        return getattr(importlib.import_module("mpcbuilder.driving.envs.highway"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
