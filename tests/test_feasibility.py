"""The MPC Switcher's feasibility check (paper Section IV-D, eq. 15).

The scenarios are built so the answer is known by hand: with the shifted previous inputs
all zero, the ego keeps v = 25 m/s on y = 0, so ``x_k = 1.25 k`` exactly (Δτ = 0.05), and a
stationary vehicle at ``x_pv`` on the ego's lane is inside the (8 m, 3 m) ellipse from the
first ``k`` with ``x_pv - 1.25 k < 8``, by ``g = 8 - (x_pv - 1.25 k)``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpcbuilder import OCP, check_feasibility, shift
from mpcbuilder.primitives import (
    ConstantSpeed,
    KinematicBicycle,
    LaneChange,
    LaneKeep,
    SurroundingVehicles,
)
from mpcbuilder.report import Violation

pytestmark = pytest.mark.usefixtures("strict_ranks")

N = 20
X0 = {k: np.float32(v) for k, v in {"x": 0.0, "y": 0.0, "theta": 0.0, "v": 25.0}.items()}
ZEROS = np.zeros((N, 2), np.float32)


@jax.jit
def check(ocp, x0, previous_inputs, h_tol=1e-3):
    return check_feasibility(ocp, x0, previous_inputs, h_tol=h_tol)


@jax.jit
def rollout(ocp, x0, us):
    return ocp.rollout(x0, us)


def lane_keeping_with_vehicles(x, y=(0.0, 0.0, 0.0), active=(False, True, False)):
    return OCP(
        KinematicBicycle()
        + LaneKeep(y_ref=0.0)
        + ConstantSpeed(v_ref=25.0)
        + SurroundingVehicles(n_slots=3, x=list(x), y=list(y), active=list(active))
    )


def test_feasible_case():
    ocp = lane_keeping_with_vehicles(
        x=(0.0, 60.0, -30.0), y=(0.0, 0.0, 4.0), active=(False, True, True)
    )
    previous = np.stack([np.full(N, 0.5), np.full(N, 0.002)], 1).astype(np.float32)
    f = check(ocp, X0, previous)
    assert bool(f.feasible)
    assert (int(f.step), int(f.index), float(f.amount)) == (-1, -1, 0.0)
    assert f.per_step.shape == (N + 1,)
    assert float(jnp.max(f.per_step[: N - 1])) <= 0
    assert f.violation(ocp) is None


def test_surrounding_vehicle_entered_at_step_5_under_the_shifted_inputs():
    # The previous solution braked at its first step; shifted, that input is gone and the
    # inputs are all zero: x_k = 1.25 k, and the vehicle at 14.225 m is entered at k = 5
    # (8 - (14.225 - 6.25) = 0.025 m). Unshifted, the ego would enter only at k = 6.
    previous = ZEROS.copy()
    previous[0] = (-5.0, 0.0)
    ocp = lane_keeping_with_vehicles(x=(0.0, 14.225, 0.0))
    f = check(ocp, X0, previous)

    assert not bool(f.feasible)
    assert int(f.step) == 5
    np.testing.assert_allclose(f.amount, 0.025, atol=1e-4)
    names = ocp.inequality_names() + ocp.equality_names()
    assert names[int(f.index)] == "pv/slot[1]"
    assert float(jnp.max(f.per_step[:5])) <= 0

    v = f.violation(ocp)
    assert isinstance(v, Violation)
    assert (v.constraint, v.primitive, v.step, v.kind) == ("pv/slot[1]", "pv", 5, "inequality")
    np.testing.assert_allclose(v.amount, 0.025, atol=1e-4)
    assert "pv/slot[1]" in v.describe() and "step 5" in v.describe()

    # The check is the rollout of shift(previous): the unshifted rollout enters at k = 6.
    unshifted = np.max(np.asarray(rollout(ocp, X0, previous).g), axis=1)
    assert int(np.argmax(unshifted > 0)) == 6
    shifted = np.max(np.asarray(rollout(ocp, X0, shift(jnp.asarray(previous))).g), axis=1)
    np.testing.assert_array_equal(f.per_step, shifted)


def test_lane_change_gap_vehicle_violating_at_step_0():
    """The current state itself is checked: a car 5 m ahead in the target lane, now."""
    ocp = OCP(
        KinematicBicycle()
        + LaneChange(
            y_ref=4.0,
            gap_x=[5.0, -40.0],
            gap_v=[25.0, 25.0],
            gap_active=[True, True],
            d_safe_lc=10.0,
        )
        + ConstantSpeed(v_ref=25.0)
    )
    f = check(ocp, X0, ZEROS)
    v = f.violation(ocp)
    assert (v.constraint, v.primitive, v.step) == ("lane_change/gap[0]", "lane_change", 0)
    np.testing.assert_allclose(v.amount, 10.0 - 5.0, atol=1e-5)


def test_steps_after_n_minus_2_are_not_counted():
    # Entered at k = 19 = N - 1 (x_pv = 31: 8 - (31 - 23.75) = 0.75): reported, not counted.
    late = lane_keeping_with_vehicles(x=(0.0, 31.0, 0.0))
    f = check(late, X0, ZEROS)
    assert bool(f.feasible)
    assert float(jnp.max(f.per_step[: N - 1])) <= 0
    np.testing.assert_allclose(f.per_step[N - 1], 0.75, atol=1e-4)
    np.testing.assert_allclose(f.per_step[N], 2.0, atol=1e-4)
    # Entered at k = 18 = N - 2 (x_pv = 30: 8 - (30 - 22.5) = 0.5): counted.
    last_counted = lane_keeping_with_vehicles(x=(0.0, 30.0, 0.0))
    f = check(last_counted, X0, ZEROS)
    assert not bool(f.feasible)
    assert int(f.step) == N - 2
    np.testing.assert_allclose(f.amount, 0.5, atol=1e-4)


def test_worst_constraint_of_the_first_violating_step_is_reported():
    # Both active vehicles are entered at k = 0: slot 0 by 8 - 6 = 2, slot 2 by 8 - 3 = 5.
    ocp = lane_keeping_with_vehicles(x=(-6.0, 100.0, 3.0), active=(True, False, True))
    v = check(ocp, X0, ZEROS).violation(ocp)
    assert (v.constraint, v.step) == ("pv/slot[2]", 0)
    np.testing.assert_allclose(v.amount, 5.0, atol=1e-5)


def test_equality_violation_is_reported_with_its_kind(odometer):
    # h = [odo - target, a]: with target 0, odo_k = 1.25 k is off from k = 1 on.
    ocp = OCP(KinematicBicycle() + odometer(target=0.0, limit=1000.0))
    f = check(ocp, X0, ZEROS)
    v = f.violation(ocp)
    assert (v.constraint, v.primitive, v.step, v.kind) == (
        "odometer/target",
        "odometer",
        1,
        "equality",
    )
    np.testing.assert_allclose(v.amount, 1.25 - 1e-3, atol=1e-5)  # |h| - h_tol
    assert int(f.index) == ocp.model.n_g  # equalities come after the inequalities
    assert bool(check(ocp, X0, ZEROS, h_tol=100.0).feasible)  # |odo| <= 25 < 100


def test_no_constraints_is_feasible():
    f = check(OCP(KinematicBicycle()), X0, ZEROS)
    assert bool(f.feasible) and int(f.step) == -1
    assert f.per_step.shape == (N + 1,)


def test_a_bare_primitive_model_names_itself_as_the_violating_primitive():
    """An OCP of one primitive (no ⊕) labels its constraints without a prefix; the
    violation still names the primitive, not the constraint."""
    from mpcbuilder import Primitive, pytree_dataclass, static

    @pytree_dataclass
    class Slider(Primitive):  # p' = u, g = p - 1 <= 0
        input_names = ("u",)
        name: str = static("slider")

        def state_spec(self):
            return {"p": ()}

        def dynamics(self, x, u):
            return {"p": u[0]}

        def inequality_names(self):
            return ("p_max",)

        def inequality(self, s):
            return jnp.reshape(s.x["p"] - 1.0, (1,))

    ocp = OCP(Slider(), u_min=(-1.0,), u_max=(1.0,), dt=0.1, horizon=5)
    f = check_feasibility(ocp, {"p": 2.0}, jnp.zeros((5, 1)))  # p = 2 > 1 from step 0
    v = f.violation(ocp)
    assert (v.constraint, v.primitive, v.step) == ("p_max", "slider", 0)
    np.testing.assert_allclose(v.amount, 1.0, atol=1e-6)
