"""examples/unicycle_obstacles.py: own unicycle ⊕ goal ⊕ circular obstacles, two solvers."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np

from mpcbuilder.testing import CHECKS, check_primitive

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "unicycle_obstacles.py"


def _load():
    spec = importlib.util.spec_from_file_location("unicycle_obstacles", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolves the class's module through it
    spec.loader.exec_module(module)
    return module


def test_primitives_pass_the_conformance_battery():
    ex = _load()
    assert check_primitive(ex.Unicycle()) == CHECKS  # raises, naming the check, on failure
    assert check_primitive(ex.Goal(), partners=[ex.Unicycle()]) == CHECKS
    assert check_primitive(ex.Obstacles(), partners=[ex.Unicycle()]) == CHECKS
    assert ex.build_ocp().inequality_names() == ("obstacles/circle[0]", "obstacles/circle[1]")


def test_reaches_the_goal_through_the_gap_and_shooting_plans_cheaper():
    ex = _load()
    # The straight line is blocked: its midpoint lies inside the upper circle.
    assert ex.clearance(np.array([2.0, 0.0])) < 0.0
    r = ex.run(seconds=5.0, num_samples=256, seed=0)
    assert r["goal_distance"] < 0.3 and r["reached_s"] is not None
    # Never inside a true circle, at every plant substep (observed >= 0.06 m).
    assert r["min_clearance"] > 0.0
    x, y = r["path"].T
    y_at_gap = y[np.argmax(x >= 2.0)]  # where it first passes the circles' centres
    assert -0.55 < y_at_gap < -0.15, y_at_gap  # through the gap (observed -0.21..-0.26)
    assert r["compilations"] == 1
    mppi, shooting = r["open_loop"]["mppi"], r["open_loop"]["shooting"]
    assert all(math.isfinite(p["cost"]) for p in (mppi, shooting))
    assert mppi["max_g"] <= 0.0 and shooting["clearance"] > 0.0
    # Observed over seeds 0-4 and K = 256/512: shooting's J is 0.86-0.94 of MPPI's (its
    # smooth penalty lets it graze the 0.05 m margin: max g ~ +0.006).
    assert shooting["cost"] <= mppi["cost"], (shooting, mppi)
