"""examples/unicycle_obstacles.py: own unicycle ⊕ goal ⊕ circular obstacles, two solvers."""

from __future__ import annotations

import math

import numpy as np

from mpcbuilder.testing import CHECKS, check_primitive


def test_primitives_pass_the_conformance_battery(load_example):
    ex = load_example("unicycle_obstacles")
    assert check_primitive(ex.Unicycle()) == CHECKS  # raises, naming the check, on failure
    assert check_primitive(ex.Goal(), partners=[ex.Unicycle()]) == CHECKS
    assert check_primitive(ex.Obstacles(), partners=[ex.Unicycle()]) == CHECKS
    assert ex.build_ocp().inequality_names() == ("obstacles/circle[0]", "obstacles/circle[1]")


def test_reaches_the_goal_through_the_gap_and_shooting_plans_cheaper(load_example):
    ex = load_example("unicycle_obstacles")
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
