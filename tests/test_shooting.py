"""The single-shooting solver (mpcbuilder/solvers/shooting.py)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpcbuilder import MPPI, OCP, Shooting, ShootingParams, iocp, shift
from mpcbuilder.primitives import (
    AdaptiveCruise,
    ConstantSpeed,
    KinematicBicycle,
    LaneChange,
    LaneKeep,
)
from mpcbuilder.solvers import shooting_loss

X0 = {"x": 0.0, "y": 1.0, "theta": 0.0, "v": 25.0}


def lane_keep_ocp(**kw) -> OCP:
    return OCP(KinematicBicycle() + LaneKeep(y_ref=0.0) + ConstantSpeed(v_ref=20.0), **kw)


@pytest.fixture(scope="module")
def solver() -> Shooting:
    # Shared across tests that do not count compilations: one compile per structure.
    return Shooting(num_iters=20)


def test_loss_is_the_smooth_penalty_form():
    ocp = OCP(
        KinematicBicycle() + LaneKeep(y_ref=0.0, y_min=0.5) + ConstantSpeed(a_max=0.5),
        horizon=8,
    )
    us = jnp.tile(jnp.array([1.0, 0.05]), (8, 1))
    traj = ocp.rollout(X0, us)
    expected = (
        traj.total_cost + 7.0 * jnp.sum(jnp.maximum(traj.g, 0.0) ** 2) + 3.0 * jnp.sum(traj.h**2)
    )
    assert float(jnp.sum(jnp.maximum(traj.g, 0.0))) > 0  # the penalty is really exercised
    np.testing.assert_allclose(
        shooting_loss(ocp, X0, us, rho_g=7.0, rho_h=3.0), expected, rtol=1e-6
    )


def test_reduces_cost_from_warm_start(solver):
    ocp = lane_keep_ocp()
    state = solver.init(ocp)
    result, state = solver.step(ocp, state, X0)
    warm = shooting_loss(ocp, X0, shift(jnp.zeros((20, 2))), rho_g=1000.0, rho_h=1000.0)
    np.testing.assert_allclose(result.losses[0], warm, rtol=1e-6)
    assert result.losses.shape == (21,) and int(result.iterations) == 20
    assert float(result.loss) < 0.8 * float(result.losses[0])
    assert float(result.loss) == float(jnp.min(result.losses))
    assert int(result.best_iteration) == int(jnp.argmin(result.losses))
    # The OCP's own cost J falls too, and the result is consistent with its nominal.
    assert float(result.cost) < float(ocp.total_cost(X0, jnp.zeros((20, 2))))
    np.testing.assert_allclose(result.cost, result.trajectory.total_cost, rtol=1e-6)
    np.testing.assert_array_equal(result.u, result.nominal[0])
    np.testing.assert_array_equal(state.nominal, result.nominal)
    # Warm-started from the shifted solution, the next step keeps improving.
    result2, _ = solver.step(ocp, state, X0)
    assert float(result2.loss) <= float(result2.losses[0])
    assert float(result2.losses[0]) < float(result.losses[0])


def test_never_worse_than_the_warm_start(solver):
    # A step size far too large makes Adam overshoot; the best iterate is kept instead.
    ocp = lane_keep_ocp()
    params = ShootingParams(learning_rate=(5.0, 5.0), num_iters=20)  # same shapes: no retrace
    result, _ = solver.step(ocp, solver.init(ocp), X0, params)
    assert float(result.loss) <= float(result.losses[0])
    assert np.all(np.isfinite(np.asarray(result.losses)))


def test_respects_input_bounds(solver):
    # The task wants more than U allows: full throttle to 40 m/s, and a lane 4 m away.
    ocp = OCP(
        KinematicBicycle() + LaneKeep(y_ref=4.0) + ConstantSpeed(v_ref=40.0, a_max=10.0),
        u_min=(-1.0, -0.05),
        u_max=(1.0, 0.05),
    )
    params = ShootingParams(learning_rate=(1.0, 0.1), num_iters=20)
    # Start outside U on purpose: the warm start is projected as well.
    state = solver.init(ocp, nominal=jnp.tile(jnp.array([4.0, -0.5]), (20, 1)))
    x0 = {"x": 0.0, "y": 0.0, "theta": 0.0, "v": 20.0}
    for _ in range(3):
        result, state = solver.step(ocp, state, x0, params)
        us = np.asarray(result.nominal)
        assert np.all(us >= np.asarray(ocp.u_min)) and np.all(us <= np.asarray(ocp.u_max))
    assert np.isclose(us[:, 0].max(), 1.0)  # the throttle bound is active


def test_solves_an_iocp_like_mppi(solver):
    lk = OCP(KinematicBicycle() + LaneKeep(y_ref=0.0) + ConstantSpeed(v_ref=25.0))
    # A car alongside in the target lane: the target's gap constraint is violated now, so
    # the iOCP's penalty is active and the solver has to trade it against J_A.
    lc = OCP(
        KinematicBicycle()
        + LaneChange(y_ref=4.0, gap_x=[3.0, -40.0], gap_v=[25.0, 25.0], gap_active=[True, False])
        + ConstantSpeed(v_ref=25.0)
    )
    ocp = iocp(lk, lc)
    x0 = {"x": 0.0, "y": 0.0, "theta": 0.0, "v": 25.0}
    state = solver.init(ocp)
    for _ in range(3):
        before = state
        result, state = solver.step(ocp, state, x0)
    # The reported loss is the iOCP's penalised loss of the returned sequence.
    np.testing.assert_allclose(
        result.loss,
        shooting_loss(ocp, x0, result.nominal, before.u_prev, 1000.0, 1000.0),
        rtol=1e-5,
    )
    assert result.trajectory.g.shape == (21, lk.model.n_g)  # prev's constraints only
    assert {"A/y", "B/y"} <= set(result.trajectory.states)
    # The penalty on the target's gap made the solver move the car: first-step loss falls.
    first, _ = solver.step(ocp, solver.init(ocp), x0)
    assert float(first.loss) < 0.9 * float(first.losses[0])
    # MPPI takes the very same object.
    mppi = MPPI(num_samples=64)
    mres, _ = mppi.step(ocp, mppi.init(ocp), x0)
    assert mres.nominal.shape == result.nominal.shape


def test_no_recompilation_when_numbers_change():
    solver = Shooting(num_iters=5)
    ocp = lane_keep_ocp()
    state = solver.init(ocp)
    _, state = solver.step(ocp, state, X0)
    assert solver.compilations == 1
    # Numbers everywhere: x0 (ints too), references, weights, dt, U, ρ, learning rate.
    ocp2 = OCP(
        KinematicBicycle(l_f=2.0) + LaneKeep(y_ref=4.0) + ConstantSpeed(v_ref=30.0),
        u_min=(-3.0, -0.5),
        u_max=(2.0, 0.5),
        dt=0.1,
    )
    params = ShootingParams(learning_rate=(0.1, 0.001), rho_g=10.0, rho_h=5.0, num_iters=5)
    _, state = solver.step(ocp2, state, {"x": 3, "y": 2, "theta": 0, "v": 20}, params)
    _, state = solver.step(ocp, state, {"x": 1.0, "y": -0.5, "theta": 0.01, "v": 22.0})
    assert solver.compilations == 1
    # A new structure compiles once, and is cached.
    ocp3 = OCP(ocp.model + AdaptiveCruise(x_lead=50.0, v_lead=20.0))
    for _ in range(2):
        solver.step(ocp3, solver.init(ocp3), X0)
    solver.step(ocp, state, X0)
    assert solver.compilations == 2
    # The iteration count is structure (static).
    solver.step(ocp, state, X0, ShootingParams(num_iters=3))
    assert solver.compilations == 3


def test_deterministic(solver):
    ocp = lane_keep_ocp()

    def run():
        state = solver.init(ocp)
        assert not hasattr(state, "key")  # nothing random to seed
        results = []
        for y in (1.0, 0.9, 0.7):
            result, state = solver.step(ocp, state, {**X0, "y": y})
            results.append(result)
        return results, state

    a, b = run(), run()
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_zero_iterations_returns_the_projected_warm_start():
    ocp = lane_keep_ocp(horizon=6)
    solver = Shooting(num_iters=0)
    nominal = jnp.tile(jnp.array([9.0, 0.1]), (6, 1))
    result, _ = solver.step(ocp, solver.init(ocp, nominal=nominal), X0)
    np.testing.assert_allclose(result.nominal, ocp.clip(shift(nominal)))
    assert result.losses.shape == (1,) and int(result.best_iteration) == 0
