"""examples/pendulum_swing_up.py: a one-input primitive of one's own, swung up by MPPI."""

from __future__ import annotations

import numpy as np

from mpcbuilder import OCP
from mpcbuilder.testing import CHECKS, check_primitive


def test_primitives_pass_the_conformance_battery(load_example):
    ex = load_example("pendulum_swing_up")
    assert check_primitive(ex.Pendulum()) == CHECKS  # raises, naming the check, on failure
    assert check_primitive(ex.Upright(), partners=[ex.Pendulum()]) == CHECKS
    ocp = OCP(ex.Pendulum() + ex.Upright())
    assert ocp.input_names == ("torque",) and ocp.n_u == 1
    np.testing.assert_allclose(ocp.u_max, [ex.TAU_MAX])  # the declared motor limit


def test_swings_up_from_hanging_and_holds_upright(load_example):
    ex = load_example("pendulum_swing_up")
    r = ex.run(seconds=11.0, num_samples=256, seed=0)
    phi = ex.wrap(r["phi"])
    # It starts hanging and the motor alone cannot lift it: it has to swing.
    assert abs(phi[0]) > 3.0 and ex.TAU_MAX < 9.81
    assert r["max_torque"] <= ex.TAU_MAX + 1e-6
    # Up within 10 s (observed 6.9-8.7 s over seeds and K = 256/512), then held:
    # |phi| < 0.2 rad from swing_up_s to the end, i.e. for at least the last second.
    assert r["swing_up_s"] < 10.0, r["swing_up_s"]
    assert r["hold_error_last_s"] < ex.HOLD_TOL
    assert np.abs(phi[r["t"] >= r["swing_up_s"]]).max() < ex.HOLD_TOL
    assert r["compilations"] == 1
