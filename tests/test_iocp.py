"""The intermediate OCP (paper Algorithm 1)."""

from __future__ import annotations

import chex
import hypothesis.strategies as st
import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis.extra.numpy import arrays

from mpcbuilder import MPPI, OCP, check_feasibility, iocp
from mpcbuilder.primitives import (
    AdaptiveCruise,
    ConstantSpeed,
    KinematicBicycle,
    LaneChange,
    LaneKeep,
    SurroundingVehicles,
)

pytestmark = pytest.mark.usefixtures("strict_ranks")

N = 20
Q_LAT = (1.0, 2.0, 3.0, 4.0, 0.5)
Q_LON = (0.7, 0.2, 0.03)
X0 = {k: np.float32(v) for k, v in {"x": 0.0, "y": 0.3, "theta": 0.0, "v": 25.0}.items()}
RHO_G, RHO_H = 3.0, 0.5


def prev_ocp():
    """O_A: keep lane 0 at constant speed, a vehicle 30 m ahead in the next lane."""
    return OCP(
        KinematicBicycle()
        + LaneKeep(y_ref=0.0, weights=Q_LAT)
        + ConstantSpeed(v_ref=25.0, weights=Q_LON)
        + SurroundingVehicles(
            n_slots=2, x=[30.0, 0.0], y=[4.0, 0.0], vx=[25.0, 0.0], active=[True, False]
        )
    )


def target_ocp(odometer):
    """O_B: change to lane 1 behind a leader, with a gap vehicle 8 m ahead (infeasible)."""
    return OCP(
        KinematicBicycle()
        + LaneChange(
            y_ref=4.0,
            weights=Q_LAT,
            gap_x=[8.0, -30.0],
            gap_v=[25.0, 25.0],
            gap_active=[True, True],
        )
        + AdaptiveCruise(x_lead=25.0, v_lead=20.0, brake_decel=4.0, weights=Q_LON)
        + odometer(target=10.0)
    )


@jax.jit
def rollout(ocp, x0, us):
    return ocp.rollout(x0, us)


@jax.jit
def feasibility(ocp, x0, us):
    return check_feasibility(ocp, x0, us)


def penalty(traj_b, rho_g=RHO_G, rho_h=RHO_H):
    """Algorithm 1, line 7, per stage: ρ_g Σ max(0, g_B)^2 + ρ_h ||h_B||^2."""
    g, h = np.asarray(traj_b.g, np.float64), np.asarray(traj_b.h, np.float64)
    return rho_g * np.sum(np.maximum(g, 0.0) ** 2, axis=1) + rho_h * np.sum(h**2, axis=1)


@pytest.fixture
def inputs(rng):
    return np.stack([rng.uniform(-2, 2, N), rng.uniform(-0.05, 0.05, N)], 1).astype(np.float32)


def test_constraints_are_prevs_exactly(odometer, inputs):
    prev, target = prev_ocp(), target_ocp(odometer)
    io = iocp(prev, target, RHO_G, RHO_H)
    assert io.inequality_names() == prev.inequality_names()
    assert io.equality_names() == prev.equality_names()
    t_io, t_a = rollout(io, X0, inputs), rollout(prev, X0, inputs)
    np.testing.assert_array_equal(t_io.g, t_a.g)
    np.testing.assert_array_equal(t_io.h, t_a.h)
    # The target's constraints (here violated) are not among them.
    assert float(np.max(rollout(target, X0, inputs).g)) > 0 >= float(np.max(t_a.g))


@pytest.mark.parametrize("include_target_cost", [False, True])
def test_cost_is_prev_cost_plus_target_penalty(include_target_cost, odometer, inputs):
    prev, target = prev_ocp(), target_ocp(odometer)
    io = iocp(prev, target, RHO_G, RHO_H, include_target_cost=include_target_cost)
    t_io, t_a, t_b = (rollout(o, X0, inputs) for o in (io, prev, target))
    pen = penalty(t_b)
    expected = np.asarray(t_a.cost, np.float64) + pen
    if include_target_cost:
        expected = expected + np.asarray(t_b.cost, np.float64)
    # Stages 0..N-1 (the terminal stage carries no penalty: tested below).
    np.testing.assert_allclose(t_io.cost[:N], expected[:N], rtol=1e-5)
    # Both kinds of penalty are at work in this scenario.
    assert np.any(np.asarray(t_b.g) > 0) and np.any(np.asarray(t_b.h) != 0)
    assert np.all(pen[:N] > 0)


def test_default_is_algorithm_1_without_the_target_cost(odometer, inputs):
    prev, target = prev_ocp(), target_ocp(odometer)
    io = iocp(prev, target)
    assert io.model.include_target_cost is False
    rho_g, rho_h = float(np.asarray(io.model.rho_g)), float(np.asarray(io.model.rho_h))
    t_io, t_a, t_b = (rollout(o, X0, inputs) for o in (io, prev, target))
    expected = np.asarray(t_a.cost, np.float64) + penalty(t_b, rho_g, rho_h)
    np.testing.assert_allclose(t_io.cost[:N], expected[:N], rtol=1e-5)


def test_no_target_penalty_at_the_terminal_stage(odometer, inputs):
    prev, target = prev_ocp(), target_ocp(odometer)
    io = iocp(prev, target, RHO_G, RHO_H)
    t_io, t_a, t_b = (rollout(o, X0, inputs) for o in (io, prev, target))
    assert penalty(t_b)[N] > 0  # the target is violated at k = N too
    np.testing.assert_allclose(t_io.cost[N], t_a.cost[N], rtol=1e-5)


def test_both_copies_start_from_the_same_state_and_share_the_input(odometer, inputs):
    prev, target = prev_ocp(), target_ocp(odometer)
    io = iocp(prev, target)
    assert io.state_spec() == {
        **{f"A/{k}": v for k, v in prev.state_spec().items()},
        **{f"B/{k}": v for k, v in target.state_spec().items()},
    }
    assert io.model.state_dim() == prev.model.state_dim() + target.model.state_dim()

    x = io.initial_state(X0)
    for name in ("x", "y", "theta", "v"):
        assert float(x[f"A/{name}"]) == float(x[f"B/{name}"]) == float(X0[name])
    np.testing.assert_array_equal(x["A/pv_x"], [30.0, 0.0])  # carried by prev's primitive
    assert float(x["B/odo"]) == 0.0  # carried by target's primitive

    t_io, t_a, t_b = (rollout(o, X0, inputs) for o in (io, prev, target))
    chex.assert_trees_all_close(
        {k: t_io.states[f"A/{k}"] for k in prev.state_spec()}, t_a.states, rtol=1e-6
    )
    chex.assert_trees_all_close(
        {k: t_io.states[f"B/{k}"] for k in target.state_spec()}, t_b.states, rtol=1e-6
    )


def test_horizons_must_agree(odometer):
    with pytest.raises(ValueError, match="horizons differ: 20 vs 10"):
        iocp(prev_ocp(), target_ocp(odometer).replace(horizon=10))


@settings(max_examples=25, deadline=None)
@given(
    us=arrays(np.float32, (N, 2), elements=st.floats(-1.0, 1.0, width=32)),
    y=st.floats(-2.0, 10.0, width=32),
    delta_scale=st.sampled_from([0.0, 0.1, 0.5]),
)
def test_iocp_feasible_iff_prev_feasible(us, y, delta_scale, odometer):
    """Reverting to prev is feasible whenever the iOCP is: the constraints are the same."""
    us = us * np.array([5.0, delta_scale], np.float32)
    x0 = dict(X0, y=np.float32(y))
    prev, target = prev_ocp(), target_ocp(odometer)
    io = iocp(prev, target)
    f_io, f_a = feasibility(io, x0, us), feasibility(prev, x0, us)
    assert bool(f_io.feasible) == bool(f_a.feasible)
    chex.assert_trees_all_equal(f_io, f_a)


def test_reverting_after_mppi_on_the_iocp_is_feasible(odometer):
    prev, target = prev_ocp(), target_ocp(odometer)
    io = iocp(prev, target)
    solver = MPPI(num_samples=256)
    state = solver.init(io)
    x0 = dict(X0)
    with jax.numpy_rank_promotion("raise"):
        for _ in range(3):
            result, state = solver.step(io, state, x0)
    chex.assert_tree_all_finite(result)
    assert solver.compilations == 1
    # The iOCP's predicted trajectory is feasible (for prev's constraints, its own) ...
    assert float(np.max(result.trajectory.g)) <= 0
    # ... so prev, rolled out with the same inputs from the same x(t), is feasible too.
    t_a = rollout(prev, x0, result.nominal)
    np.testing.assert_array_equal(t_a.g, result.trajectory.g)
    assert float(np.max(t_a.g)) <= 0
