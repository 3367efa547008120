"""The MPPI solver: closed loops on the KBM, numerical robustness, compilation counts.

Closed loops simulate the ego with the model itself (forward Euler, Δτ = 0.05 s, as
highway-env does at 20 Hz). They pass their weights explicitly (``Q_LAT``, ``Q_LON``) so
that re-tuning the library's defaults does not silently change what they test; the lane
change is also run once with the library defaults, as a regression check of those.

Compiling an MPPI step is the slow part of this module, so tests that do not count
compilations share a few module-scoped solvers, one per OCP structure.
"""

from __future__ import annotations

import dataclasses
import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpcbuilder import MPPI, OCP, MPPIParams, Penalty, Primitive, shift
from mpcbuilder._pytree import pytree_dataclass, static
from mpcbuilder.primitive import INPUTS
from mpcbuilder.primitives import (
    AdaptiveCruise,
    ConstantSpeed,
    KinematicBicycle,
    LaneChange,
    LaneKeep,
    SurroundingVehicles,
)
from mpcbuilder.solvers.mppi import mppi_step

K = 256
N = 20
DT = 0.05
KBM = KinematicBicycle()
#: Lateral weights Q = (y, theta, theta_dot, delta, delta_dot) that make a clean 4 m lane
#: change at 25 m/s with λ = 10 and the paper's noise: over 8 seeds each at K = 256 and
#: 512, peak y <= 4.06 m and |y - 4| < 0.5 m from t <= 1.25 s on.
Q_LAT = (1.0, 100.0, 5.0, 5.0, 0.1)
#: Longitudinal weights Q = (speed or gap error, a, a_dot). The jerk weight must stay
#: small: with 0.01, the white acceleration noise (rates ~ 40 m/s^3) dominates every
#: sample's cost and both the lane change and the ACC loop fail.
Q_LON = (0.5, 0.05, 5e-4)
NOISE = (math.sqrt(2.0), 0.1)  # the paper's variances 2.0 and 0.01


def solver(num_samples=K, **kw):
    kw.setdefault("temperature", 10.0)
    kw.setdefault("noise_std", NOISE)
    kw.setdefault("penalty", Penalty(mu=100.0))
    return MPPI(num_samples=num_samples, **kw)


def ego(x=0.0, y=0.0, theta=0.0, v=25.0):
    return {"x": x, "y": y, "theta": theta, "v": v}


@jax.jit
def simulate(x, u):
    """One step of the plant: the KBM itself, forward Euler."""
    f = KBM.dynamics(x, u)
    return {k: x[k] + f[k] * DT for k in x}


def as_state(x):
    return {k: jnp.asarray(v, jnp.float32) for k, v in x.items()}


# ----------------------------------------------------------------------------------------
# Closed loops
# ----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def lane_change_solver():
    return solver()


@pytest.mark.parametrize("weights", ["explicit", "library_defaults"])
def test_lane_change_closed_loop(weights, lane_change_solver):
    if weights == "explicit":
        lc = LaneChange(y_ref=4.0, weights=Q_LAT, y_min=-1.0, y_max=9.0)
        cs = ConstantSpeed(v_ref=25.0, weights=Q_LON)
    else:
        lc, cs = LaneChange(y_ref=4.0, y_min=-1.0, y_max=9.0), ConstantSpeed(v_ref=25.0)
    ocp = OCP(KBM + lc + cs)
    mppi = lane_change_solver
    state = mppi.init(ocp, key=0)
    x = as_state(ego())
    ys = []
    for _ in range(100):  # 5 s
        result, state = mppi.step(ocp, state, x)
        x = simulate(x, result.u)
        ys.append(float(x["y"]))
    ys = np.array(ys)
    t = DT * np.arange(1, len(ys) + 1)

    assert np.all((-1.0 <= ys) & (ys <= 9.0)), "left the road bounds"
    inside = np.abs(ys - 4.0) < 0.5
    assert inside.any(), f"never reached the target lane: max y {ys.max():.2f}"
    first = int(np.argmax(inside))
    assert t[first] <= 3.0, f"lane change took {t[first]:.2f} s"
    assert inside[first:].all(), f"left the target lane again: y = {ys[first:].round(2)}"
    assert ys.max() < 4.5, f"overshoot to y = {ys.max():.2f}"
    assert mppi.compilations == 1  # numbers only, across both parametrizations


def test_acc_keeps_the_gap_to_a_leader_appearing_close_ahead():
    """A leader cuts in 25 m ahead at 15 m/s (ego 25 m/s): the gap stays above d_safe."""
    d_safe, brake = 10.0, 4.0
    mppi = solver()
    lk = LaneKeep(y_ref=0.0, weights=Q_LAT)

    def ocp_for(x_lead):
        acc = AdaptiveCruise(
            x_lead=x_lead,
            v_lead=15.0,
            d_acc=20.0,
            d_safe_acc=d_safe,
            brake_decel=brake,
            weights=Q_LON,
        )
        return OCP(KBM + lk + acc)

    x_lead = 25.0
    state = mppi.init(ocp_for(x_lead), key=0)
    x = as_state(ego())
    gaps, speeds = [], []
    for _ in range(120):  # 6 s
        result, state = mppi.step(ocp_for(x_lead), state, x)  # the leader, as measured now
        x = simulate(x, result.u)
        x_lead += 15.0 * DT
        gaps.append(x_lead - float(x["x"]))
        speeds.append(float(x["v"]))
    gaps = np.array(gaps)
    assert gaps.min() > d_safe, f"gap fell to {gaps.min():.2f} m"
    assert speeds[-1] < 16.0  # it did slow down to the leader's speed
    assert mppi.compilations == 1  # a moving leader is numbers only


# ----------------------------------------------------------------------------------------
# All-infeasible starts and non-finite costs
# ----------------------------------------------------------------------------------------


def pv_ocp(
    pv_x=(40.0, 0.0), pv_y=(4.0, 0.0), pv_vx=(25.0, 0.0), u_min=(-5.0, -0.785), u_max=(5.0, 0.785)
):
    return OCP(
        KBM
        + LaneKeep(y_ref=0.0, weights=Q_LAT, y_min=-1.0, y_max=9.0)
        + ConstantSpeed(v_ref=25.0, weights=Q_LON)
        + SurroundingVehicles(
            n_slots=2, x=list(pv_x), y=list(pv_y), vx=list(pv_vx), active=[True, False]
        ),
        u_min=u_min,
        u_max=u_max,
    )


@pytest.fixture(scope="module")
def pv_solver():
    return solver()


@pytest.mark.parametrize(
    "case",
    ["inside_an_ellipse", "off_the_road", "inside_and_off_the_road_cold"],
)
def test_all_infeasible_start_gives_finite_inputs_and_weights(case, pv_solver):
    ocp, x0, params = pv_ocp(pv_x=(2.0, 0.0), pv_y=(0.0, 0.0)), ego(), None
    if case == "off_the_road":
        ocp, x0 = pv_ocp(), ego(y=12.0)  # y_max = 9
    elif case == "inside_and_off_the_road_cold":
        ocp, x0 = pv_ocp(pv_x=(2.0, 0.0), pv_y=(11.0, 0.0)), ego(y=11.0)
        params = dataclasses.replace(pv_solver.params, temperature=1e-6)
    state = pv_solver.init(ocp, key=3)
    for _ in range(3):
        result, state = pv_solver.step(ocp, state, x0, params)
        # Every sample violates at k = 0 (the current state itself): all pay at least μ.
        assert float(result.min_cost) >= 100.0
        chex.assert_tree_all_finite(result)
        chex.assert_tree_all_finite(state.nominal)
        # The costs still order the samples (none is clamped to one value: uniform weights
        # would give ESS = K = 256), so the weights exp(-(S - min S) / λ) pick a few: the
        # mean sample cost is hundreds above the minimum (>> λ = 10), measured ESS <= 1.4.
        assert float(result.mean_cost) - float(result.min_cost) > 40.0 * 10.0
        if case == "inside_and_off_the_road_cold":
            # λ = 1e-6: every sample but the best has weight exp(-ΔS / 1e-6) = 0.
            assert float(result.ess) == pytest.approx(1.0, abs=1e-6)
        else:
            assert 1.0 <= float(result.ess) < 16.0
        chex.assert_shape(result.u, (2,))
    assert pv_solver.compilations == 1


@pytree_dataclass
class Fragile(Primitive):
    """A user primitive whose cost is NaN for braking (sqrt of a negative a)."""

    name: str = static("fragile")
    input_names = INPUTS

    def cost(self, s):
        return jnp.sqrt(s.u[0])


def test_nan_sample_costs_get_no_weight():
    ocp = OCP(KBM + ConstantSpeed(weights=Q_LON) + Fragile())
    mppi = solver(num_samples=64)
    result, state = mppi.step(ocp, mppi.init(ocp), ego())
    chex.assert_tree_all_finite((result.u, result.nominal, result.ess, result.min_cost))
    # Almost every sample brakes at some step (NaN cost); the nominal (all zeros) does not.
    assert float(jnp.min(result.nominal[:, 0])) >= 0.0


# ----------------------------------------------------------------------------------------
# K = 1, PRNG key, warm start, clipping
# ----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def single_sample():
    """K = 1 without the nominal: the update is one perturbed sequence."""
    return solver(num_samples=1, include_nominal=False)


def test_k_equal_one(single_sample):
    ocp = pv_ocp()
    result, state = single_sample.step(ocp, single_sample.init(ocp), ego())
    chex.assert_tree_all_finite(result)
    chex.assert_shape((result.u, result.nominal), [(2,), (N, 2)])
    chex.assert_shape(result.trajectory.states["x"], (N + 1,))
    np.testing.assert_allclose(result.ess, 1.0)
    assert float(jnp.max(jnp.abs(result.nominal))) > 0  # a perturbed sample was applied


def test_warm_start_is_the_shifted_nominal(single_sample):
    """Without noise, the one sample is the warm start û(k + 1 | t - 1), clipped to U."""
    ocp = pv_ocp()
    silent = dataclasses.replace(single_sample.params, noise_std=(0.0, 0.0))
    nominal = jnp.stack([jnp.linspace(-1.0, 1.0, N), jnp.linspace(0.0, 0.05, N)], 1)
    start = single_sample.init(ocp)._replace(nominal=nominal)
    result, state = single_sample.step(ocp, start, ego(), silent)
    np.testing.assert_allclose(result.nominal, shift(nominal), rtol=1e-6)
    np.testing.assert_allclose(result.u, nominal[1], rtol=1e-6)
    np.testing.assert_allclose(state.u_prev, result.u)
    np.testing.assert_allclose(state.nominal, result.nominal)
    assert single_sample.compilations == 1


def test_prng_key_advances(single_sample):
    ocp = pv_ocp()
    s0 = single_sample.init(ocp, key=7)
    chex.assert_trees_all_equal(
        jax.random.key_data(s0.key),
        jax.random.key_data(single_sample.init(ocp, jax.random.key(7)).key),
    )
    r1, s1 = single_sample.step(ocp, s0, ego())
    r2, s2 = single_sample.step(ocp, s1, ego())
    keys = [np.asarray(jax.random.key_data(s.key)) for s in (s0, s1, s2)]
    assert not np.array_equal(keys[0], keys[1]) and not np.array_equal(keys[1], keys[2])
    assert (int(s1.step), int(s2.step)) == (1, 2)
    # Pure: the same state gives the same step; another key gives other samples.
    again, _ = single_sample.step(ocp, s0, ego())
    chex.assert_trees_all_equal(again.nominal, r1.nominal)
    other, _ = single_sample.step(ocp, s0._replace(key=s1.key), ego())
    assert not np.allclose(other.nominal, r1.nominal)


def test_nominal_is_clipped_to_the_input_bounds(pv_solver):
    lo, hi = np.array([-1.0, -0.05]), np.array([0.5, 0.05])
    ocp = pv_ocp(u_min=tuple(lo), u_max=tuple(hi))  # bounds are numbers: same structure
    loud = dataclasses.replace(pv_solver.params, noise_std=(10.0, 1.0))
    state = pv_solver.init(ocp)._replace(nominal=jnp.full((N, 2), 100.0, jnp.float32))
    for _ in range(3):
        result, state = pv_solver.step(ocp, state, ego(), loud)
        assert np.all(np.asarray(result.nominal) >= lo - 1e-6)
        assert np.all(np.asarray(result.nominal) <= hi + 1e-6)
        assert np.all((lo - 1e-6 <= np.asarray(result.u)) & (np.asarray(result.u) <= hi + 1e-6))
    assert pv_solver.compilations == 1


@pytree_dataclass
class Broadcasting(Primitive):
    """A user primitive with a rank-promotion bug: ``(2,) + (1, 2)`` broadcasts to (1, 2)."""

    name: str = static("broadcasting")
    input_names = INPUTS

    def cost(self, s):
        return jnp.sum(s.u + jnp.ones((1, 2)))


def test_mppi_step_under_strict_rank_promotion():
    ocp = OCP(KBM + ConstantSpeed())
    mppi = solver(num_samples=4)
    with jax.numpy_rank_promotion("raise"):
        result, state = mppi.step(ocp, mppi.init(ocp), ego())
        # The check is live for the step: the same solver raises on a primitive that
        # promotes a rank, so a broadcasting bug in the library would fail the step above.
        buggy = OCP(KBM + ConstantSpeed() + Broadcasting())
        with pytest.raises(ValueError, match="rank_promotion"):
            mppi.step(buggy, mppi.init(buggy), ego())
    chex.assert_shape((result.u, result.nominal, state.nominal), [(2,), (N, 2), (N, 2)])
    chex.assert_tree_all_finite((result.u, result.nominal, result.ess, result.min_cost))
    assert 1.0 <= float(result.ess) <= 4.0
    # Without the strict mode the buggy primitive compiles (numpy broadcasting allows it).
    result, _ = mppi.step(buggy, mppi.init(buggy), ego())
    chex.assert_tree_all_finite(result.u)


# ----------------------------------------------------------------------------------------
# Compilation counts
# ----------------------------------------------------------------------------------------


def scene(n_slots=2, acc=False, **numbers):
    n = dict(y_ref=4.0, v_ref=25.0, q_lat=Q_LAT, q_lon=Q_LON, pv_x=0.0, active=False)
    n.update(numbers)
    model = (
        KBM
        + LaneChange(y_ref=n["y_ref"], weights=n["q_lat"])
        + ConstantSpeed(v_ref=n["v_ref"], weights=n["q_lon"])
        + SurroundingVehicles(
            n_slots=n_slots,
            x=np.full(n_slots, n["pv_x"]),
            y=np.full(n_slots, 4.0),
            active=np.full(n_slots, n["active"]),
        )
    )
    if acc:
        model = model + AdaptiveCruise(x_lead=40.0, v_lead=20.0, brake_decel=4.0)
    return OCP(model)


def test_numbers_never_recompile_and_each_new_structure_compiles_once():
    mppi = solver(num_samples=64)
    state = mppi.init(scene())
    variations = [
        (scene(), ego(), None),
        (scene(), {"x": 3, "y": 1, "theta": 0, "v": 24}, None),  # Python ints
        (scene(), {k: np.float64(v) for k, v in ego(y=0.5).items()}, None),
        (scene(), {k: jnp.asarray(v) for k, v in ego(v=20.0).items()}, None),  # weak
        (scene(y_ref=0, v_ref=20), ego(), None),  # references
        (scene(pv_x=15.0, active=True), ego(), None),  # vehicle states and mask
        (scene(q_lat=(2, 3, 4, 5, 6), q_lon=[1, 1, 1]), ego(), None),  # weights
        (scene(), ego(), dataclasses.replace(mppi.params, temperature=3)),  # λ
        (scene(), ego(), dataclasses.replace(mppi.params, penalty=Penalty(mu=5.0))),  # μ
        (scene().replace(dt=0.04, u_max=(3.0, 0.5)), ego(), None),  # Δτ, bounds
    ]
    for ocp, x0, params in variations:
        result, state = mppi.step(ocp, state, x0, params)
    chex.assert_tree_all_finite(result)
    assert mppi.compilations == 1

    shaped = dataclasses.replace(mppi.params, penalty=Penalty(quadratic=1.0))
    mppi.step(scene(), state, ego(), shaped)  # shaping on: a structure (the term exists) ...
    shaped = dataclasses.replace(mppi.params, penalty=Penalty(quadratic=2.5))
    mppi.step(scene(), state, ego(), shaped)  # ... its weight only a number
    assert mppi.compilations == 2
    mppi.step(scene(acc=True), state, ego())  # + AdaptiveCruise: a new structure
    assert mppi.compilations == 3
    mppi.step(scene(acc=True, y_ref=8.0, pv_x=-10.0), state, ego(x=5.0))
    assert mppi.compilations == 3
    mppi.step(scene(n_slots=3), state, ego())  # n_slots 2 -> 3
    assert mppi.compilations == 4
    for ocp in (scene(), scene(acc=True), scene(n_slots=3, v_ref=30.0)):  # all cached
        mppi.step(ocp, state, ego())
    assert mppi.compilations == 4


def test_jitted_step_traces_once_with_chex():
    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(params, ocp, state, x0):
        return mppi_step(params, ocp, state, x0)

    def lane_keeping(y_ref, v_ref, q_lat=Q_LAT):
        return OCP(
            KBM + LaneKeep(y_ref=y_ref, weights=q_lat) + ConstantSpeed(v_ref=v_ref, weights=Q_LON)
        )

    chex.clear_trace_counter()
    params = MPPIParams(temperature=10.0, noise_std=NOISE, num_samples=32)
    state = MPPI(num_samples=32).init(lane_keeping(0.0, 25.0))
    for i, ocp in enumerate(
        [
            lane_keeping(0.0, 25.0),
            lane_keeping(4, 30),
            lane_keeping(8.0, 20.0, q_lat=[1, 2, 3, 4, 5]),
        ]
    ):
        x0 = as_state(ego(x=float(i), y=0.1 * i))
        result, state = step(params, ocp, state, x0)  # a second trace raises
        params = dataclasses.replace(params, temperature=10.0 + i, penalty=Penalty(mu=100.0 - i))
    chex.assert_tree_all_finite(result)


def test_predict_false_skips_the_rollout_and_changes_nothing_else():
    ocp = scene(pv_x=15.0, active=True)
    full, lean = solver(num_samples=64), solver(num_samples=64, predict=False)
    s_full, s_lean = full.init(ocp), lean.init(ocp)
    for _ in range(3):
        r_full, s_full = full.step(ocp, s_full, ego())
        r_lean, s_lean = lean.step(ocp, s_lean, ego())
        np.testing.assert_allclose(r_lean.nominal, r_full.nominal, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(r_lean.ess, r_full.ess, rtol=1e-5)
    assert r_lean.trajectory is None and r_lean.cost is None
    assert r_full.trajectory is not None
    # Its compiled program has no second (unbatched) rollout: one while loop, not two.
    args = (lean.params, ocp, s_lean, {k: np.float32(v) for k, v in ego().items()})
    count = lambda m, a: m._step.get(*a).lower(*a).as_text().count("stablehlo.while")  # noqa: E731
    assert count(lean, args) == 1
    assert count(full, (full.params, *args[1:])) == 2


def test_the_builder_refuses_a_solver_that_does_not_predict():
    from mpcbuilder.driving.builder import MPCBuilder

    with pytest.raises(ValueError, match="predict=True"):
        MPCBuilder(solver=MPPI(num_samples=64, predict=False))


def test_control_cost_tilts_the_update_towards_zero_input_as_the_theory_says():
    """With zero stage cost the sample cost is γ λ Σ_t u ε / σ² only, so the weights are
    exp(-γ Σ_t u z_t / σ): an exponential tilt of the Gaussian z by -γ u / σ per step,
    whose weighted mean input is u + σ (-γ u / σ) = (1 - γ) u. At u = 2, σ = 1: γ = 0
    keeps 2, γ = 0.5 gives 1 (K = 4096: the weighted mean's error is a few hundredths)."""
    from mpcbuilder import MPPI, OCP, Primitive, pytree_dataclass, static

    @pytree_dataclass
    class Free(Primitive):  # p' = u, no cost, no constraints
        input_names = ("u",)
        name: str = static("free")

        def state_spec(self):
            return {"p": ()}

        def dynamics(self, x, u):
            return {"p": u[0]}

    ocp = OCP(Free(), u_min=(-100.0,), u_max=(100.0,), dt=0.1, horizon=1)
    means = {}
    for gamma in (0.0, 0.5):
        solver = MPPI(num_samples=4096, temperature=1.0, noise_std=(1.0,), control_cost=gamma)
        state = solver.init(ocp)._replace(nominal=jnp.full((1, 1), 2.0))
        result, _ = solver.step(ocp, state, {"p": 0.0})
        means[gamma] = float(result.u[0])
    assert abs(means[0.0] - 2.0) < 0.1 and abs(means[0.5] - 1.0) < 0.15, means
    with pytest.raises(ValueError, match="control_cost"):
        MPPI(control_cost=-1.0)
