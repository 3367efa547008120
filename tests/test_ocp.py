"""The OCP: Euler rollout (eq. 5), stage conventions, the MPPI cost (eq. 14), dtypes."""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpcbuilder import OCP, CompositionError, Penalty, shift
from mpcbuilder.primitives import (
    AdaptiveCruise,
    ConstantSpeed,
    KinematicBicycle,
    LaneChange,
    LaneKeep,
    SurroundingVehicles,
)

pytestmark = pytest.mark.usefixtures("strict_ranks")

N, DT = 20, 0.05
Q_LAT = (1.0, 2.0, 3.0, 4.0, 0.5)
Q_LON = (0.7, 0.2, 0.03)
X0 = {"x": 0.0, "y": 0.5, "theta": 0.02, "v": 24.0}  # float32 below, so jit sees one type
X0 = {k: np.float32(v) for k, v in X0.items()}
PV = dict(x=[30.0, -10.0], y=[4.0, 0.0], vx=[20.0, 27.0], vy=[0.5, 0.0])
GAP = dict(gap_x=[40.0, -15.0], gap_v=[22.0, 26.0], gap_active=[True, True])


@jax.jit
def rollout(ocp, x0, us, u_prev=None):
    """One compiled rollout per OCP structure (eager ``lax.scan`` would compile per call)."""
    return ocp.rollout(x0, us, u_prev)


@jax.jit
def mppi_cost(ocp, x0, us, penalty):
    return ocp.mppi_cost(x0, us, None, penalty)


def make_ocp(odometer, y_max=9.0, target=10.0, horizon=N):
    model = (
        KinematicBicycle()
        + LaneChange(
            y_ref=4.0,
            weights=Q_LAT,
            y_min=-1.0,
            y_max=y_max,
            delta_min=-0.3,
            delta_max=0.3,
            d_safe_lc=10.0,
            **GAP,
        )
        + ConstantSpeed(v_ref=25.0, weights=Q_LON, a_min=-5.0, a_max=3.0)
        + SurroundingVehicles(n_slots=2, active=[True, False], **PV)
        + odometer(target=target, limit=20.0, weight=0.5)
    )
    return OCP(model, u_min=(-5.0, -math.pi / 4), u_max=(5.0, math.pi / 4), dt=DT, horizon=horizon)


def random_inputs(rng, n=N):
    return np.stack([rng.uniform(-5, 5, n), rng.uniform(-0.35, 0.35, n)], axis=1)


def hand_rollout(us, x0=X0, dt=DT):
    """Forward Euler of eq. (5), written out in float64 (ego, vehicles, odometer)."""
    s = {k: float(v) for k, v in x0.items()} | {"odo": 0.0}
    pv_x, pv_y = np.array(PV["x"]), np.array(PV["y"])
    rows = []
    for k in range(len(us) + 1):
        rows.append(
            dict(
                s,
                pv_x=pv_x.copy(),
                pv_y=pv_y.copy(),
                pv_vx=np.array(PV["vx"]),
                pv_vy=np.array(PV["vy"]),
            )
        )
        if k == len(us):
            break
        a, delta = us[k]
        beta = math.atan(0.5 * math.tan(delta))
        v, th = s["v"], s["theta"]
        s = {
            "x": s["x"] + v * math.cos(th + beta) * dt,
            "y": s["y"] + v * math.sin(th + beta) * dt,
            "theta": th + v * math.sin(beta) / 2.5 * dt,
            "v": v + a * dt,
            "odo": s["odo"] + v * dt,
        }
        pv_x = pv_x + np.array(PV["vx"]) * dt
        pv_y = pv_y + np.array(PV["vy"]) * dt
    return rows


def hand_stages(us, u_prev=(0.0, 0.0), dt=DT):
    """(x_k, u_k, u_{k-1}, t_k) for k = 0..N: the terminal stage holds the last input."""
    rows = hand_rollout(us)
    out = []
    for k, x in enumerate(rows):
        if k < len(us):
            u, up = us[k], (us[k - 1] if k > 0 else u_prev)
        else:
            u = up = us[-1]
        out.append((x, np.asarray(u, float), np.asarray(up, float), k * dt))
    return out


def hand_cost(x, u, up, dt=DT, target=10.0):
    beta = math.atan(0.5 * math.tan(u[1]))
    theta_dot = x["v"] * math.sin(beta) / 2.5
    lat = (x["y"] - 4.0, x["theta"], theta_dot, u[1], (u[1] - up[1]) / dt)
    lon = (x["v"] - 25.0, u[0], (u[0] - up[0]) / dt)
    return (
        sum(q * e * e for q, e in zip(Q_LAT, lat, strict=True))
        + sum(q * e * e for q, e in zip(Q_LON, lon, strict=True))
        + 0.5 * (x["odo"] - target) ** 2
    )


def hand_constraints(x, u, t, y_max=9.0, target=10.0):
    gap_x = np.array(GAP["gap_x"]) + np.array(GAP["gap_v"]) * t
    dx, dy = x["x"] - x["pv_x"][0], x["y"] - x["pv_y"][0]
    g = [
        -1.0 - x["y"],
        x["y"] - y_max,
        -0.3 - u[1],
        u[1] - 0.3,
        *(10.0 - abs(x["x"] - gap_x)),
        -5.0 - u[0],
        u[0] - 3.0,
        8.0 * (1 - math.sqrt((dx / 8.0) ** 2 + (dy / 3.0) ** 2)),
        -1.0,
        x["odo"] - 20.0,
    ]
    h = [x["odo"] - target, u[0]]
    return np.array(g), np.array(h)


# ----------------------------------------------------------------------------------------
# Rollout and stage conventions
# ----------------------------------------------------------------------------------------


def test_euler_rollout_matches_a_hand_loop(odometer, rng):
    ocp = make_ocp(odometer)
    us = random_inputs(rng)
    traj = rollout(ocp, X0, us)
    rows = hand_rollout(us)
    for name, shape in ocp.state_spec().items():
        chex.assert_shape(traj.states[name], (N + 1, *shape))
        expected = np.array([r[name] for r in rows])
        np.testing.assert_allclose(traj.states[name], expected, rtol=1e-4, atol=1e-4, err_msg=name)
    # The vehicles the PV primitive carries start where it says, then move at constant
    # velocity; vx, vy stay constant.
    np.testing.assert_allclose(traj.states["pv_vx"], np.tile(PV["vx"], (N + 1, 1)))
    chex.assert_shape((traj.cost, traj.g, traj.h), [(N + 1,), (N + 1, 11), (N + 1, 2)])


def test_stage_costs_and_constraints_follow_the_stage_convention(odometer, rng):
    """Stage k < N sees (x_k, u_k, u_{k-1}); stage N sees x_N with u_{N-1} held."""
    ocp = make_ocp(odometer)
    us = random_inputs(rng)
    u_prev = np.array([0.4, -0.02])
    traj = rollout(ocp, X0, us, u_prev)
    for k, (x, u, up, t) in enumerate(hand_stages(us, u_prev)):
        np.testing.assert_allclose(traj.cost[k], hand_cost(x, u, up), rtol=2e-4, err_msg=k)
        g, h = hand_constraints(x, u, t)
        np.testing.assert_allclose(traj.g[k], g, rtol=1e-4, atol=2e-4, err_msg=str(k))
        np.testing.assert_allclose(traj.h[k], h, rtol=1e-4, atol=2e-4, err_msg=str(k))


def test_terminal_stage_has_no_rate_terms():
    """Only the rate terms weigh: stage N costs 0 (input held), stage N-1 does not."""
    rate_only = OCP(
        KinematicBicycle()
        + ConstantSpeed(weights=(0.0, 0.0, 1.0))
        + LaneKeep(weights=(0.0, 0.0, 0.0, 0.0, 1.0))
    )
    us = np.zeros((N, 2))
    us[-1] = (1.0, 0.01)
    cost = rollout(rate_only, X0, us).cost
    assert float(cost[N]) == 0.0
    np.testing.assert_allclose(cost[N - 1], (1.0 / DT) ** 2 + (0.01 / DT) ** 2, rtol=1e-4)
    np.testing.assert_allclose(cost[: N - 1], 0.0)


def test_default_previous_input_is_zero(odometer, rng):
    ocp = make_ocp(odometer)
    us = random_inputs(rng)
    default = rollout(ocp, X0, us)
    chex.assert_trees_all_equal(default, rollout(ocp, X0, us, np.zeros(2, np.float32)))
    moved = rollout(ocp, X0, us, np.array([1.0, 0.1], np.float32))
    assert float(moved.cost[0]) != float(default.cost[0])
    np.testing.assert_array_equal(moved.cost[1:], default.cost[1:])


def test_total_cost_is_the_sum_of_stage_costs(odometer, rng):
    ocp = make_ocp(odometer)
    us = random_inputs(rng)
    traj = rollout(ocp, X0, us)
    np.testing.assert_allclose(jax.jit(OCP.total_cost)(ocp, X0, us), jnp.sum(traj.cost), rtol=1e-6)
    np.testing.assert_allclose(traj.total_cost, jnp.sum(traj.cost), rtol=1e-6)


# ----------------------------------------------------------------------------------------
# The MPPI stage cost C_k = J_k + μ (count of violated entries) (+ quadratic shaping)
# ----------------------------------------------------------------------------------------


def test_penalty_counts_by_hand():
    g = jnp.array([-1.0, 0.0, 0.5, 2.0])  # g = 0 is satisfied (g <= 0)
    h = jnp.array([5e-4, -2e-3, 0.0])  # |h| <= h_tol = 1e-3 is satisfied
    np.testing.assert_allclose(Penalty()(g, h), 100.0 * (2 + 1))
    np.testing.assert_allclose(Penalty(count="any")(g, h), 100.0 * (1 + 1))
    np.testing.assert_allclose(
        Penalty(mu=7.0, quadratic=2.0)(g, h),
        7.0 * 3 + 2.0 * (0.25 + 4.0 + 5e-4**2 + 2e-3**2),
        rtol=1e-6,
    )
    np.testing.assert_allclose(Penalty(h_tol=1e-4)(g, h), 100.0 * (2 + 2))
    assert float(Penalty()(jnp.zeros((0,)), jnp.zeros((0,)))) == 0.0
    assert float(Penalty(count="any")(jnp.zeros((0,)), jnp.zeros((0,)))) == 0.0
    with pytest.raises(ValueError, match="count"):
        Penalty(count="all")


def test_penalty_per_primitive_counts_each_primitives_violation_once():
    """Table I's form: one indicator per primitive, i.e. per constraint group."""
    from mpcbuilder import Primitive

    class Two(Primitive):  # two leaf primitives' groups: g1 2 violations; g2 none, h2 two
        name = "two"

        def constraint_groups(self, s):
            return [
                (jnp.array([0.5, 2.0, -1.0]), jnp.zeros((0,))),
                (jnp.array([-0.1]), jnp.array([0.01, 0.02])),
            ]

        def inequality(self, s):
            return jnp.array([0.5, 2.0, -1.0, -0.1])

        def equality(self, s):
            return jnp.array([0.01, 0.02])

    model = Two()
    # each: 2 + 0 entries of g, 2 of h -> 4; primitive: group 1 (1 + 0), group 2 (0 + 1) -> 2;
    # any: one indicator for all of g (1) and all of h (1) -> 2
    assert float(Penalty().of(model, None)) == 100.0 * 4
    assert float(Penalty(count="primitive").of(model, None)) == 100.0 * 2
    assert float(Penalty(count="any").of(model, None)) == 100.0 * 2


@pytest.mark.parametrize(
    "penalty",
    [Penalty(), Penalty(mu=7.0), Penalty(count="any"), Penalty(mu=50.0, quadratic=0.3)],
    ids=["paper", "mu", "any", "quadratic"],
)
def test_mppi_cost_is_cost_plus_mu_times_violations(penalty, odometer, rng):
    ocp = make_ocp(odometer, y_max=0.6)  # y crosses y_max; a leaves [-5, 3]; odo != target
    us = random_inputs(rng)
    traj = rollout(ocp, X0, us)
    g, h = np.asarray(traj.g), np.asarray(traj.h)
    g_viol, h_viol = g > 0, np.abs(h) > 1e-3
    if penalty.count == "any":
        count = g_viol.any(axis=1).sum() + h_viol.any(axis=1).sum()
    else:
        count = g_viol.sum() + h_viol.sum()
    smooth = np.sum(np.maximum(g, 0.0) ** 2) + np.sum(h**2)
    mu, quad = float(np.asarray(penalty.mu)), float(np.asarray(penalty.quadratic))
    expected = float(np.sum(traj.cost)) + mu * count + quad * smooth
    np.testing.assert_allclose(mppi_cost(ocp, X0, us, penalty), expected, rtol=1e-5)
    # The scenario does tell the counting rules apart (several violations in one step).
    assert (g_viol.sum(axis=1) > 1).any() and h_viol.any()


def test_mppi_cost_default_penalty_is_the_papers(odometer, rng):
    ocp = make_ocp(odometer, y_max=0.6)
    us = random_inputs(rng)
    assert float(np.asarray(Penalty().mu)) == 100.0
    assert float(np.asarray(Penalty().quadratic)) == 0.0
    np.testing.assert_array_equal(
        jax.jit(OCP.mppi_cost)(ocp, X0, us), mppi_cost(ocp, X0, us, Penalty())
    )


# ----------------------------------------------------------------------------------------
# float32 everywhere, no recompiles from weak types
# ----------------------------------------------------------------------------------------


def test_float32_everywhere_even_with_x64_enabled(odometer):
    with jax.enable_x64(True):
        ocp = make_ocp(odometer)
        for leaf in jax.tree.leaves(ocp):
            assert np.asarray(leaf).dtype in (np.float32, np.bool_)
        x0 = {"x": 0, "y": np.float64(0.5), "theta": 0.02, "v": 24}  # ints, float64
        us = np.zeros((N, 2), np.float64)
        traj = ocp.rollout(x0, us, np.zeros(2, np.float64))
        for leaf in jax.tree.leaves(traj):
            assert leaf.dtype == jnp.float32
        assert ocp.mppi_cost(x0, us).dtype == jnp.float32
        for v in ocp.initial_state(x0).values():
            assert v.dtype == jnp.float32


def test_python_numbers_become_strong_float32_and_do_not_retrace():
    @jax.jit
    @chex.assert_max_traces(n=1)
    def total(ocp, x0, us):
        return ocp.total_cost(x0, us)

    chex.clear_trace_counter()
    x0 = {k: np.float32(v) for k, v in X0.items()}
    us = np.zeros((N, 2), np.float32)
    numbers = [
        dict(v_ref=25, dt=0.05, u_min=[-5, -1], y_ref=4),
        dict(v_ref=25.0, dt=np.float64(0.04), u_min=(-4.0, -0.5), y_ref=3.5),
        dict(v_ref=np.float32(24.0), dt=np.array(0.05), u_min=np.array([-3, -1]), y_ref=0),
        dict(
            v_ref=jnp.asarray(23.0),
            dt=jnp.asarray(0.05),
            u_min=jnp.array([-5.0, -1.0]),
            y_ref=jnp.asarray(4),
        ),  # weakly typed / int jax arrays
    ]
    for n in numbers:
        ocp = OCP(
            KinematicBicycle() + LaneKeep(y_ref=n["y_ref"]) + ConstantSpeed(v_ref=n["v_ref"]),
            dt=n["dt"],
            u_min=n["u_min"],
        )
        for leaf in jax.tree.leaves(ocp):
            assert np.asarray(leaf).dtype == np.float32
            assert not getattr(leaf, "weak_type", False)
        total(ocp, x0, us)  # a second trace raises


# ----------------------------------------------------------------------------------------
# Construction, initial state, shift, clip, replace
# ----------------------------------------------------------------------------------------


def test_construction_errors():
    model = KinematicBicycle() + LaneKeep()
    with pytest.raises(ValueError, match="horizon must be a positive int"):
        OCP(model, horizon=0)
    with pytest.raises(ValueError, match="horizon must be a positive int"):
        OCP(model, horizon=2.5)
    with pytest.raises(ValueError, match=r"OCP\.u_min must have shape \(2,\)"):
        OCP(model, u_min=(-5.0, -1.0, 0.0))
    with pytest.raises(ValueError, match=r"rollout\.us must have shape \(20, 2\)"):
        OCP(model).rollout(X0, np.zeros((10, 2)))
    assert isinstance(OCP([KinematicBicycle(), LaneKeep()]).model.members[1], LaneKeep)
    with pytest.raises(CompositionError):
        OCP(LaneKeep())


def test_initial_state(odometer):
    ocp = make_ocp(odometer)
    x = ocp.initial_state(dict(X0, ignored=123.0))  # extra entries are ignored
    assert set(x) == set(ocp.state_spec())
    np.testing.assert_allclose(x["pv_x"], PV["x"])  # carried by the primitive
    np.testing.assert_allclose(x["odo"], 0.0)
    overridden = ocp.initial_state(dict(X0, pv_x=3.0))  # x0 wins, broadcast to the slots
    np.testing.assert_allclose(overridden["pv_x"], [3.0, 3.0])
    with pytest.raises(KeyError, match=r"initial state 'theta' of '.*' missing: give it in x0"):
        ocp.initial_state({"x": 0.0, "y": 0.0, "v": 25.0})


def test_shift_drops_the_first_input_and_repeats_the_last():
    us = jnp.arange(10.0).reshape(5, 2)
    np.testing.assert_array_equal(shift(us), [[2, 3], [4, 5], [6, 7], [8, 9], [8, 9]])


def test_clip_to_the_input_bounds():
    ocp = OCP(KinematicBicycle(), u_min=(-2.0, -0.1), u_max=(1.0, 0.2))
    us = jnp.array([[-3.0, 0.5], [0.5, -0.5], [4.0, 0.0]] + [[0.0, 0.0]] * (N - 3))
    clipped = ocp.clip(us)
    np.testing.assert_allclose(clipped[:3], [[-2.0, 0.2], [0.5, -0.1], [1.0, 0.0]])


def test_clip_under_strict_rank_promotion():
    # Broadcasting U explicitly: no implicit rank promotion, for either input layout.
    ocp = OCP(KinematicBicycle())
    with jax.numpy_rank_promotion("raise"):
        clipped = ocp.clip(jnp.full((N, 2), 9.0))
        batched = ocp.clip(jnp.full((N, 2, 7), -9.0), axis=1)
    np.testing.assert_allclose(clipped, np.broadcast_to(np.asarray(ocp.u_max), (N, 2)))
    np.testing.assert_allclose(batched[:, :, 0], np.broadcast_to(np.asarray(ocp.u_min), (N, 2)))


def test_replace_keeps_the_structure_for_numbers_only(odometer):
    ocp = make_ocp(odometer)
    assert jax.tree.structure(ocp.replace(dt=0.1)) == jax.tree.structure(ocp)
    assert jax.tree.structure(ocp.replace(horizon=10)) != jax.tree.structure(ocp)
    assert ocp.replace(horizon=10).rollout(X0, np.zeros((10, 2))).cost.shape == (11,)
    with_acc = ocp.replace(model=ocp.model + AdaptiveCruise(x_lead=50.0, v_lead=20.0))
    assert with_acc.model.n_g == ocp.model.n_g + 3


def test_input_driven_states_are_found_by_dependency():
    # The ego moves with the inputs; the surrounding vehicles (constant velocity) and a
    # state that no dynamics touches do not.
    ocp = OCP(KinematicBicycle() + LaneKeep() + SurroundingVehicles(n_slots=2))
    x0 = ocp.initial_state({"x": 0.0, "y": 0.0, "theta": 0.0, "v": 20.0})
    moved = ocp.input_driven_states(x0, jnp.zeros(2))
    assert moved == {"x", "y", "theta", "v"}


@pytest.mark.parametrize("n_slots", [0, 2, 12])
def test_the_rollout_loops_take_the_ocps_numbers_as_one_operand(n_slots):
    # Every array a scan body closes over becomes an operand of XLA's while loop, each
    # materialised on its own; the OCP's numbers go in as one vector (ocp._loop_numbers).
    ocp = OCP(
        KinematicBicycle()
        + LaneChange(y_ref=4.0)
        + ConstantSpeed(v_ref=25.0)
        + SurroundingVehicles(n_slots=n_slots)
    )
    x0 = {"x": 0.0, "y": 0.0, "theta": 0.0, "v": 25.0}
    u_prev = np.zeros(2, np.float32)

    def scan_consts(fn, *args):
        eqns = [e for e in jax.make_jaxpr(fn)(*args).jaxpr.eqns if e.primitive.name == "scan"]
        assert len(eqns) == 1
        return [v.aval.shape for v in eqns[0].invars[: eqns[0].params["num_consts"]]]

    samples = np.zeros((ocp.horizon, 2, 8), np.float32)
    (shape,) = scan_consts(lambda o, s: o.mppi_costs(x0, s, u_prev, Penalty()), ocp, samples)
    assert len(shape) == 1  # one flat vector, however many numbers the OCP has
    us = np.zeros((ocp.horizon, 2), np.float32)
    for method in (OCP.rollout, OCP.total_cost, OCP.mppi_cost):
        assert len(scan_consts(lambda o, u, m=method: m(o, x0, u, u_prev), ocp, us)) == 1
