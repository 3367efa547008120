"""Table I primitives against values computed by hand from their documented formulas.

Every expected number below is computed in float64 with :mod:`math` from the formula the
docstring (and the paper's Table I) writes, at a known state, never by calling the
primitive a second time. Weights and bounds are passed explicitly, so the tests do not
depend on tuned defaults; where a default *is* the point (the paper's form), it says so.
"""

from __future__ import annotations

import dataclasses
import math

import chex
import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings

from mpcbuilder import Empty
from mpcbuilder.primitives import (
    AdaptiveCruise,
    ConstantSpeed,
    KinematicBicycle,
    LaneChange,
    LaneKeep,
    SurroundingVehicles,
)

pytestmark = pytest.mark.usefixtures("strict_ranks")

DT = 0.05
Q_LAT = (1.0, 2.0, 3.0, 4.0, 0.5)  # (y, theta, theta_dot, delta, delta_dot)
Q_LON = (0.7, 0.2, 0.03)  # (speed or gap error, a, a_dot)


def close(actual, expected, rtol=1e-5, atol=1e-5):
    np.testing.assert_allclose(np.asarray(actual, np.float64), expected, rtol=rtol, atol=atol)


def yaw_rate(v, delta, l_f=2.5, l_r=2.5):
    """``theta_dot`` of the slip-angle bicycle, by hand."""
    beta = math.atan(l_r / (l_f + l_r) * math.tan(delta))
    return v * math.sin(beta) / l_r


def lateral_cost(q, y, y_ref, theta, v, delta, delta_prev, dt=DT):
    """Table I's ``{||y||^2 + ||theta||^2 + ||theta_dot||^2 + ||delta||^2 + ||delta_dot||^2}_Q``."""
    theta_dot = yaw_rate(v, delta)
    delta_dot = (delta - delta_prev) / dt
    terms = ((y - y_ref) ** 2, theta**2, theta_dot**2, delta**2, delta_dot**2)
    return sum(qi * t for qi, t in zip(q, terms, strict=True))


# ----------------------------------------------------------------------------------------
# KBM
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("l_f,l_r", [(2.5, 2.5), (1.2, 1.6)])
def test_kbm_derivatives_are_the_slip_angle_bicycle(l_f, l_r, make_stage, evaluate):
    kbm = KinematicBicycle(l_f=l_f, l_r=l_r)
    x = {"x": 3.0, "y": 1.5, "theta": 0.3, "v": 20.0}
    a, delta = 1.5, 0.1
    cost, g, h, f = evaluate(kbm, make_stage(kbm, x, (a, delta)))

    beta = math.atan(l_r / (l_f + l_r) * math.tan(delta))
    close(f["x"], 20.0 * math.cos(0.3 + beta))
    close(f["y"], 20.0 * math.sin(0.3 + beta))
    close(f["theta"], 20.0 * math.sin(beta) / l_r)
    close(f["v"], a)
    # Table I: J = 0, g = h = empty.
    assert float(cost) == 0.0
    chex.assert_shape(g, (0,))
    chex.assert_shape(h, (0,))


def test_kbm_defaults_are_highway_env_vehicle(make_stage, evaluate):
    """beta = arctan(1/2 tan delta) and theta_dot = v sin(beta) / 2.5 (length 5 m)."""
    kbm = KinematicBicycle()
    assert kbm.state_spec() == {"x": (), "y": (), "theta": (), "v": ()}
    assert kbm.input_names == ("a", "delta")
    delta = 0.0785
    _, _, _, f = evaluate(
        kbm, make_stage(kbm, {"x": 0.0, "y": 0.0, "theta": 0.0, "v": 25.0}, (2.0, delta))
    )
    beta = math.atan(0.5 * math.tan(delta))
    close(f["theta"], 25.0 * math.sin(beta) / 2.5)
    close(f["y"], 25.0 * math.sin(beta))


@settings(max_examples=30, deadline=None)
@given(
    theta=st.floats(-3.1, 3.1),
    v=st.floats(0.0, 40.0),
    delta=st.floats(-0.78, 0.78),
    l_f=st.floats(0.5, 3.0),
    l_r=st.floats(0.5, 3.0),
)
def test_kbm_tan_free_form_equals_arctan_form(theta, v, delta, l_f, l_r, make_stage, evaluate):
    """The implementation avoids tan/arctan; it must equal beta = arctan(l_r/(l_f+l_r) tan d)."""
    kbm = KinematicBicycle(l_f=l_f, l_r=l_r)
    _, _, _, f = evaluate(
        kbm, make_stage(kbm, {"x": 0.0, "y": 0.0, "theta": theta, "v": v}, (0.0, delta))
    )
    beta = math.atan(l_r / (l_f + l_r) * math.tan(delta))
    close(f["x"], v * math.cos(theta + beta), atol=1e-4)
    close(f["y"], v * math.sin(theta + beta), atol=1e-4)
    close(f["theta"], v * math.sin(beta) / l_r, atol=1e-4)


# ----------------------------------------------------------------------------------------
# LK
# ----------------------------------------------------------------------------------------


def test_lane_keep_cost_and_bounds_by_hand(make_stage, evaluate):
    kbm = KinematicBicycle()
    lk = LaneKeep(y_ref=0.5, weights=Q_LAT, y_min=-1.0, y_max=9.0, delta_min=-0.3, delta_max=0.3)
    x = {"x": 0.0, "y": 0.7, "theta": 0.05, "v": 20.0}
    u, u_prev = (0.2, 0.04), (0.1, 0.01)
    cost, g, h, _ = evaluate(kbm + lk, make_stage(kbm, x, u, u_prev))

    # theta_dot from the model (KBM at v=20, delta=0.04), delta_dot = (0.04-0.01)/0.05 = 0.6.
    expected = lateral_cost(Q_LAT, 0.7, 0.5, 0.05, 20.0, 0.04, 0.01)
    close(cost, expected)
    close(g, [-1.0 - 0.7, 0.7 - 9.0, -0.3 - 0.04, 0.04 - 0.3])
    chex.assert_shape(h, (0,))
    assert lk.inequality_names() == ("y_min", "y_max", "delta_min", "delta_max")
    assert lk.state_spec() == {}
    assert set(lk.required_states()) == {"y", "theta"}


def test_lane_keep_rate_uses_the_stage_dt(make_stage, evaluate):
    """delta_dot = (delta_k - delta_{k-1}) / dt with the OCP's dt, not a constant."""
    kbm = KinematicBicycle()
    q = (0.0, 0.0, 0.0, 0.0, 1.0)  # delta_dot only
    lk = LaneKeep(weights=q)
    for dt in (0.05, 0.1):
        cost, *_ = evaluate(
            kbm + lk,
            make_stage(kbm, dict(x=0.0, y=0.0, theta=0.0, v=25.0), (0.0, 0.03), (0.0, 0.01), dt=dt),
        )
        close(cost, (0.02 / dt) ** 2, rtol=1e-4)


def test_lane_keep_violations_have_the_documented_sign(make_stage, evaluate):
    kbm = KinematicBicycle()
    lk = LaneKeep(weights=Q_LAT, y_min=-1.0, y_max=9.0, delta_min=-0.3, delta_max=0.3)
    x = {"x": 0.0, "y": 9.5, "theta": 0.0, "v": 25.0}
    _, g, _, _ = evaluate(kbm + lk, make_stage(kbm, x, (0.0, -0.35)))
    close(g, [-10.5, 0.5, 0.05, -0.65])


# ----------------------------------------------------------------------------------------
# LC
# ----------------------------------------------------------------------------------------


def _lane_change(**kw):
    base = dict(
        y_ref=4.0,
        weights=Q_LAT,
        y_min=-1.0,
        y_max=9.0,
        delta_min=-0.3,
        delta_max=0.3,
        d_safe_lc=10.0,
        n_gap=3,
        gap_x=(30.0, -5.0, 12.0),
        gap_v=(20.0, 26.0, 0.0),
        gap_active=(True, True, False),
    )
    base.update(kw)
    return LaneChange(**base)


def test_lane_change_cost_is_lane_keep_towards_target(make_stage, evaluate):
    kbm = KinematicBicycle()
    lc = _lane_change()
    x = {"x": 12.0, "y": 1.0, "theta": 0.04, "v": 22.0}
    cost, g, h, _ = evaluate(kbm + lc, make_stage(kbm, x, (0.3, 0.02), (0.0, 0.03), t=0.25))
    close(cost, lateral_cost(Q_LAT, 1.0, 4.0, 0.04, 22.0, 0.02, 0.03))
    chex.assert_shape(g, (4 + 3,))
    chex.assert_shape(h, (0,))
    assert lc.inequality_names() == (
        "y_min",
        "y_max",
        "delta_min",
        "delta_max",
        "gap[0]",
        "gap[1]",
        "gap[2]",
    )


def test_lane_change_gap_constraint_predicts_constant_speed(make_stage, evaluate):
    """g_gap = d_safe_lc - |x - (gap_x + gap_v t)|, inactive slots report -d_safe_lc."""
    kbm = KinematicBicycle()
    lc = _lane_change()
    t = 0.25
    x = {"x": 12.0, "y": 1.0, "theta": 0.0, "v": 22.0}
    _, g, _, _ = evaluate(kbm + lc, make_stage(kbm, x, (0.0, 0.0), t=t))
    x_pv = (30.0 + 20.0 * t, -5.0 + 26.0 * t)  # (35, 1.5)
    close(g[4:], [10.0 - abs(12.0 - x_pv[0]), 10.0 - abs(12.0 - x_pv[1]), -10.0])
    # The gap vehicle in slot 2 sits exactly on the ego (x = 12) but is inactive: masked.

    # The same vehicles at t = 0 and the ego alongside the first: violated by 5 m.
    x["x"] = 25.0
    _, g0, _, _ = evaluate(kbm + lc, make_stage(kbm, x, (0.0, 0.0), t=0.0))
    close(g0[4:], [10.0 - 5.0, 10.0 - 30.0, -10.0])
    # Longitudinal only (Table I): the ego's lateral position does not enter.
    x["y"] = 4.0
    _, g1, _, _ = evaluate(kbm + lc, make_stage(kbm, x, (0.0, 0.0), t=0.0))
    close(g1[4:], g0[4:])


# ----------------------------------------------------------------------------------------
# CS
# ----------------------------------------------------------------------------------------


def test_constant_speed_by_hand(make_stage, evaluate):
    kbm = KinematicBicycle()
    cs = ConstantSpeed(v_ref=25.0, weights=Q_LON, a_min=-5.0, a_max=3.0)
    x = {"x": 0.0, "y": 0.0, "theta": 0.0, "v": 22.0}
    cost, g, h, _ = evaluate(kbm + cs, make_stage(kbm, x, (1.0, 0.0), (-0.5, 0.0)))
    a_dot = (1.0 - (-0.5)) / DT  # 30 m/s^3
    close(cost, 0.7 * (22.0 - 25.0) ** 2 + 0.2 * 1.0**2 + 0.03 * a_dot**2, rtol=1e-4)
    close(g, [-5.0 - 1.0, 1.0 - 3.0])
    chex.assert_shape(h, (0,))
    assert cs.inequality_names() == ("a_min", "a_max")

    _, g_fast, _, _ = evaluate(kbm + cs, make_stage(kbm, x, (4.0, 0.0)))
    close(g_fast, [-9.0, 1.0])  # a = 4 > a_max = 3


# ----------------------------------------------------------------------------------------
# ACC
# ----------------------------------------------------------------------------------------


def _target_gap(acc, d_acc, v):
    # ``time_gap`` (if the primitive has it) adds time_gap * v to the tracked gap; Table I
    # has a constant d_acc, which the default reproduces.
    time_gap = float(np.asarray(getattr(acc, "time_gap", 0.0)))
    return d_acc + time_gap * v


def test_adaptive_cruise_cost_and_gap_by_hand(make_stage, evaluate):
    kbm = KinematicBicycle()
    acc = AdaptiveCruise(
        x_lead=130.0, v_lead=20.0, d_acc=20.0, d_safe_acc=10.0, weights=Q_LON, a_min=-5.0, a_max=3.0
    )
    x = {"x": 100.0, "y": 0.0, "theta": 0.0, "v": 25.0}
    t = 0.5
    cost, g, h, _ = evaluate(kbm + acc, make_stage(kbm, x, (-1.0, 0.0), (0.0, 0.0), t=t))
    gap = 130.0 + 20.0 * t - 100.0  # leader predicted at constant speed: 40 m
    a_dot = -1.0 / DT
    close(
        cost,
        0.7 * (gap - _target_gap(acc, 20.0, 25.0)) ** 2 + 0.2 * 1.0 + 0.03 * a_dot**2,
        rtol=1e-4,
    )
    # Default brake_decel = inf: Table I's d_safe - gap, no closing-speed margin.
    close(g, [-5.0 + 1.0, -1.0 - 3.0, 10.0 - gap])
    chex.assert_shape(h, (0,))
    assert acc.inequality_names() == ("a_min", "a_max", "d_safe")


def test_adaptive_cruise_default_has_no_closing_speed_margin(make_stage, evaluate):
    """The paper's form by default: g = d_safe_acc - gap, even closing at 15 m/s."""
    kbm = KinematicBicycle()
    acc = AdaptiveCruise(x_lead=12.0, v_lead=10.0)
    assert math.isinf(float(np.asarray(acc.brake_decel)))
    _, g, _, _ = evaluate(
        kbm + acc, make_stage(kbm, dict(x=0.0, y=0.0, theta=0.0, v=25.0), (0.0, 0.0))
    )
    close(g[2], float(np.asarray(acc.d_safe_acc)) - 12.0)
    assert np.all(np.isfinite(np.asarray(g)))


@pytest.mark.parametrize(
    "v, v_lead, margin",
    [
        (25.0, 20.0, 5.0**2 / (2 * 4.0)),  # closing at 5 m/s: 3.125 m
        (25.0, 25.0, 0.0),  # same speed: none
        (20.0, 25.0, 0.0),  # opening: none (max(0, .))
    ],
)
def test_adaptive_cruise_closing_speed_margin(v, v_lead, margin, make_stage, evaluate):
    """d_safe(v) = d_safe_acc + max(0, v - v_lead)^2 / (2 brake_decel)."""
    kbm = KinematicBicycle()
    acc = AdaptiveCruise(
        x_lead=12.0, v_lead=v_lead, d_safe_acc=10.0, brake_decel=4.0, weights=Q_LON
    )
    _, g, _, _ = evaluate(
        kbm + acc, make_stage(kbm, dict(x=0.0, y=0.0, theta=0.0, v=v), (0.0, 0.0))
    )
    close(g[2], 10.0 + margin - 12.0)


def test_closing_speed_margin_changes_feasibility(make_stage, evaluate):
    """A 12 m gap closing at 5 m/s: feasible in the paper's form, violated with b = 4."""
    kbm = KinematicBicycle()
    stage = make_stage(kbm, dict(x=0.0, y=0.0, theta=0.0, v=25.0), (0.0, 0.0))
    paper = AdaptiveCruise(x_lead=12.0, v_lead=20.0, d_safe_acc=10.0)
    braking = AdaptiveCruise(x_lead=12.0, v_lead=20.0, d_safe_acc=10.0, brake_decel=4.0)
    assert float(evaluate(kbm + paper, stage)[1][2]) < 0
    close(evaluate(kbm + braking, stage)[1][2], 1.125)


def test_adaptive_cruise_predicts_a_braking_leader_until_it_stops(make_stage, evaluate):
    """A leader 50 m ahead at 20 m/s braking at 5 m/s^2: at t = 1 s it is 20 - 2.5 = 17.5 m
    further at 15 m/s; it stops after 4 s, 40 m further, and stays there."""
    kbm = KinematicBicycle()
    acc = AdaptiveCruise(
        x_lead=50.0, v_lead=20.0, a_lead=-5.0, d_safe_acc=10.0, brake_decel=4.0, weights=Q_LON
    )
    x = {"x": 0.0, "y": 0.0, "theta": 0.0, "v": 25.0}
    for t, x_pv, v_pv in [(1.0, 67.5, 15.0), (4.0, 90.0, 0.0), (6.0, 90.0, 0.0)]:
        _, g, _, _ = evaluate(kbm + acc, make_stage(kbm, x, (0.0, 0.0), (0.0, 0.0), t=t))
        close(acc.leader(t), (x_pv, v_pv), atol=1e-5)
        # d_safe at the predicted leader's speed: 10 + (25 - v_pv)^2 / (2 * 4)
        close(g[2], 10.0 + (25.0 - v_pv) ** 2 / 8.0 - x_pv, rtol=1e-5)
    # an accelerating leader is held at its acceleration: 50 + 20 + 1 at t = 1 s
    close(AdaptiveCruise(x_lead=50.0, v_lead=20.0, a_lead=2.0).leader(1.0), (71.0, 22.0))


def test_adaptive_cruise_a_lead_zero_is_the_constant_speed_leader(make_stage, evaluate):
    """The default prediction is bit for bit Table I's ``x_lead + v_lead * t``."""
    kbm = KinematicBicycle()
    x = {"x": 3.0, "y": 0.0, "theta": 0.0, "v": 27.0}
    for t in (0.0, 0.35, 1.0):
        acc = AdaptiveCruise(x_lead=41.3, v_lead=21.7, brake_decel=4.0, leader_decel=4.0)
        _, g, _, _ = evaluate(kbm + acc, make_stage(kbm, x, (0.0, 0.0), (0.0, 0.0), t=t))
        x_pv = np.float32(41.3) + np.float32(21.7) * np.float32(t)
        d_safe = acc.safety_distance(np.float32(27.0), np.float32(21.7))
        assert np.asarray(g[2]) == np.asarray(d_safe - (x_pv - np.float32(3.0)))


def test_adaptive_cruise_a_lead_is_a_number_not_structure():
    """A new measured acceleration reuses the compiled program."""
    traces = []

    @jax.jit
    def gap_at_one_second(acc):
        traces.append(1)
        return acc.leader(1.0)[0]

    for a in (0.0, -3.0, 1.5):
        close(gap_at_one_second(AdaptiveCruise(x_lead=0.0, v_lead=10.0, a_lead=a)), 10 + a / 2)
    assert len(traces) == 1


def _acc_margin(v, v_lead, brake, leader, make_stage, evaluate):
    """The ACC's safety margin beyond d_safe_acc at ego speed v (gap 0 so g = d_safe)."""
    kbm = KinematicBicycle()
    acc = AdaptiveCruise(
        x_lead=0.0,
        v_lead=v_lead,
        d_safe_acc=10.0,
        brake_decel=brake,
        leader_decel=leader,
        weights=Q_LON,
    )
    stage = make_stage(kbm, dict(x=0.0, y=0.0, theta=0.0, v=v), (0.0, 0.0))
    return float(evaluate(kbm + acc, stage)[1][2]) - 10.0


@pytest.mark.parametrize(
    "v, v_lead, leader, margin",
    [
        (30.0, 10.0, 0.0, 20.0**2 / 8.0),  # constant-speed leader: 50 m, as before
        (30.0, 10.0, 4.0, (900.0 - 100.0) / 8.0),  # brakes as hard as the ego: 100 m
        # b_l = 2: the ego would match its speed after 20 / 2 = 10 s, the leader stops
        # after 10 / 2 = 5 s: the stopping distances, 900 / 8 - 100 / 4 = 87.5 m.
        (30.0, 10.0, 2.0, 112.5 - 25.0),
        # b_l = 2, closing at 5: matched after 5 / 2 = 2.5 s, the leader still at 20 m/s:
        # 5^2 / (2 * 2) = 6.25 m.
        (30.0, 25.0, 2.0, 6.25),
        (20.0, 25.0, 4.0, 0.0),  # slower than the leader, both braking alike: none
        # The leader brakes harder than the ego can: it stops first, 625 / 8 - 400 / 12.
        (25.0, 20.0, 6.0, 78.125 - 400.0 / 12.0),
    ],
)
def test_adaptive_cruise_braking_leader_margin_by_hand(
    v, v_lead, leader, margin, make_stage, evaluate
):
    close(_acc_margin(v, v_lead, 4.0, leader, make_stage, evaluate), margin, rtol=1e-5, atol=1e-3)


def test_adaptive_cruise_braking_leader_needs_a_brake_margin(make_stage, evaluate):
    """Table I's form (brake_decel = inf) has no margin whatever the leader does."""
    assert _acc_margin(30.0, 10.0, float("inf"), 4.0, make_stage, evaluate) == 0.0
    assert _acc_margin(30.0, 0.0, float("inf"), 0.0, make_stage, evaluate) == 0.0


@settings(max_examples=40, deadline=None)
@given(
    v=st.floats(0.0, 35.0),
    v_lead=st.floats(0.0, 35.0),
    leader=st.floats(0.0, 8.0),
)
def test_adaptive_cruise_margin_is_the_closest_approach_of_two_braking_cars(
    v, v_lead, leader, make_stage, evaluate
):
    """The margin equals the least gap change of the ego braking at 4 m/s^2 and its
    leader braking at ``leader`` until each stops, found by stepping both cars in time."""
    dt, b = 1e-3, 4.0
    t = np.arange(0.0, 40.0, dt)
    x_ego = np.where(t < v / b, v * t - b * t**2 / 2, v**2 / (2 * b))
    if leader > 0:
        stop = v_lead / leader
        x_lead = np.where(t < stop, v_lead * t - leader * t**2 / 2, v_lead**2 / (2 * leader))
    else:
        x_lead = v_lead * t
    closest = max(0.0, float(np.max(x_ego - x_lead)))
    margin = _acc_margin(v, v_lead, b, leader, make_stage, evaluate)
    close(margin, closest, rtol=1e-3, atol=0.02)


# ----------------------------------------------------------------------------------------
# PV
# ----------------------------------------------------------------------------------------

EGO_AT_ORIGIN = {"x": 0.0, "y": 0.0, "theta": 0.0, "v": 25.0}


def _pv_stage(pv, make_stage, ego=EGO_AT_ORIGIN):
    kbm = KinematicBicycle()
    x = dict(ego)
    x.update(pv.initial_state())
    return kbm + pv, make_stage(kbm + pv, x, (0.0, 0.0))


def test_surrounding_vehicles_euclidean_by_hand(make_stage, evaluate):
    pv = SurroundingVehicles(
        n_slots=3,
        shape="euclidean",
        d_safe=6.0,
        x=[10.0, 3.0, 0.0],
        y=[0.0, 4.0, 0.0],
        active=[True, True, False],
    )
    model, stage = _pv_stage(pv, make_stage)
    _, g, h, _ = evaluate(model, stage)
    # Table I: d_safe - sqrt((x - x_pv)^2 + (y - y_pv)^2); slot 2 (on the ego!) inactive.
    close(g, [6.0 - 10.0, 6.0 - 5.0, -1.0], atol=1e-5)
    chex.assert_shape(h, (0,))


def test_surrounding_vehicles_ellipse_by_hand(make_stage, evaluate):
    pv = SurroundingVehicles(
        n_slots=4,
        shape="ellipse",
        axes=(8.0, 3.0),
        x=[10.0, 4.0, -3.0, 0.0],
        y=[0.0, 1.0, -4.0, 0.0],
        active=[True, True, True, False],
    )
    model, stage = _pv_stage(pv, make_stage)
    _, g, _, _ = evaluate(model, stage)

    def ellipse(dx, dy, a=8.0, b=3.0):
        return a * (1.0 - math.sqrt((dx / a) ** 2 + (dy / b) ** 2))

    close(g, [ellipse(-10.0, 0.0), ellipse(-4.0, -1.0), ellipse(3.0, 4.0), -1.0], atol=1e-5)
    assert float(g[1]) > 0 > float(g[0])  # (4, 1) is inside, 10 m ahead is outside


def test_ellipse_covers_a_collision_and_allows_a_car_alongside(make_stage, evaluate):
    """The documented reason for the ellipse: the Euclidean radius cannot do both."""
    corner = {"x": 4.9, "y": 1.9, "vx": 0.0, "vy": 0.0}  # 5 m x 2 m cars: just touching
    alongside = {"x": 0.0, "y": 4.0, "vx": 0.0, "vy": 0.0}  # next lane, side by side
    for case, inside in ((corner, True), (alongside, False)):
        pv = SurroundingVehicles(n_slots=1, x=[case["x"]], y=[case["y"]], active=[True])
        model, stage = _pv_stage(pv, make_stage)
        assert (float(evaluate(model, stage)[1][0]) > 0) is inside
    euclid = SurroundingVehicles(
        n_slots=1, shape="euclidean", d_safe=6.0, x=[0.0], y=[4.0], active=[True]
    )
    model, stage = _pv_stage(euclid, make_stage)
    close(evaluate(model, stage)[1][0], 2.0)  # forbids driving alongside


def test_a_turned_body_grows_the_keep_out_region(make_stage, evaluate):
    # The seed-3 regression scene's closest step: the ego turned by -0.148 rad, a car
    # 5.05 m behind and 2.43 m to the side, straight (vy = 0). Centre to centre:
    # 8 (1 - sqrt((5.05/8)^2 + (2.43/3)^2)) = 8 (1 - sqrt(0.398477 + 0.6561)) = -0.2154,
    # satisfied, while the turned body's corner is 8 cm from the car's. With the heading,
    # the ego's box grows by 2.5 cos + 1 sin - 2.5 = 0.12013 along x and 2.5 sin + 1 cos - 1
    # = 0.35772 along y (cos 0.148 = 0.98907, sin 0.148 = 0.14746): 8 (1 - sqrt(
    # (4.92987/8)^2 + (2.07228/3)^2)) = 8 (1 - sqrt(0.379737 + 0.477150)) = 0.5945.
    # A car turned by atan2(3, 4) (sin 0.6, cos 0.8) grows by 2 + 0.6 - 2.5 = 0.1 and
    # 1.5 + 0.8 - 1 = 1.3: 8 (1 - sqrt((9.9/8)^2 + (2.7/3)^2)) for one 10 m ahead, 4 m aside.
    ego = {**EGO_AT_ORIGIN, "y": 2.43, "theta": -0.148}
    slots = dict(x=[-5.05, 10.0], y=[0.0, -1.57], vx=[17.0, 4.0], vy=[0.0, 3.0])
    blind = SurroundingVehicles(n_slots=2, active=[True, True], **slots)
    turned = SurroundingVehicles(n_slots=2, active=[True, True], heading="theta", **slots)
    g_blind = evaluate(*_pv_stage(blind, make_stage, ego))[1]
    g_turned = evaluate(*_pv_stage(turned, make_stage, ego))[1]
    close(g_blind[0], -0.2154, atol=1e-3)
    close(g_turned[0], 0.5945, atol=1e-3)
    dx, dy = 10.0 - 0.12013 - 0.1, 4.0 - 0.35772 - 1.3
    close(g_turned[1], 8.0 * (1.0 - math.sqrt((dx / 8) ** 2 + (dy / 3) ** 2)), atol=1e-4)
    assert turned.required_states() == {"x": (), "y": (), "theta": ()}
    # straight bodies: the same region
    straight = {**EGO_AT_ORIGIN, "y": 2.43}
    still = dict(slots, vy=[0.0, 0.0])
    a = SurroundingVehicles(n_slots=2, active=[True, True], **still)
    b = SurroundingVehicles(n_slots=2, active=[True, True], heading="theta", **still)
    close(
        evaluate(*_pv_stage(a, make_stage, straight))[1],
        evaluate(*_pv_stage(b, make_stage, straight))[1],
    )


def test_surrounding_vehicles_constant_velocity_model_and_names(make_stage, evaluate):
    pv = SurroundingVehicles(
        n_slots=2,
        name="rear",
        x=[-20.0, 5.0],
        y=[0.0, 4.0],
        vx=[27.0, 24.0],
        vy=[0.0, -0.5],
        active=[True, False],
    )
    assert pv.state_spec() == {n: (2,) for n in ("rear_x", "rear_y", "rear_vx", "rear_vy")}
    assert pv.inequality_names() == ("slot[0]", "slot[1]")
    assert pv.state_dim() == 8
    model, stage = _pv_stage(pv, make_stage)
    _, _, _, f = evaluate(model, stage)
    close(f["rear_x"], [27.0, 24.0])
    close(f["rear_y"], [0.0, -0.5])
    close(f["rear_vx"], [0.0, 0.0])
    close(f["rear_vy"], [0.0, 0.0])
    init = pv.initial_state()
    close(init["rear_x"], [-20.0, 5.0])
    close(init["rear_vy"], [0.0, -0.5])


def test_inactive_slots_are_satisfied_whatever_their_state(make_stage, evaluate):
    pv = SurroundingVehicles(n_slots=6)  # no vehicles: all slots at the origin, inactive
    model, stage = _pv_stage(pv, make_stage)
    close(evaluate(model, stage)[1], [-1.0] * 6)


# ----------------------------------------------------------------------------------------
# Data model: numbers are strong float32 leaves, structure is static, shapes are checked
# ----------------------------------------------------------------------------------------

ALL = [
    KinematicBicycle(l_f=2, l_r=3),
    LaneKeep(y_ref=4, weights=[1, 2, 3, 4, 5], y_min=-1, y_max=9),
    LaneChange(y_ref=4, gap_x=[1, 2], gap_v=np.array([3, 4]), gap_active=[True, False]),
    ConstantSpeed(v_ref=25, weights=np.array([1.0, 0.1, 0.01], np.float64)),
    AdaptiveCruise(x_lead=30, v_lead=np.float64(20.0), brake_decel=4),
    SurroundingVehicles(n_slots=2, x=[1, 2], y=(0, 4), active=np.array([1, 0], bool)),
    Empty(),
]


@pytest.mark.parametrize("p", ALL, ids=lambda p: type(p).__name__)
def test_numbers_become_strong_float32_leaves(p):
    for leaf in jax.tree.leaves(p):
        assert np.asarray(leaf).dtype in (np.float32, np.bool_), (type(p).__name__, leaf)
        assert not getattr(leaf, "weak_type", False)


def test_int_float_and_numpy_numbers_share_one_trace(make_stage):
    kbm = KinematicBicycle()
    stage = make_stage(kbm, dict(x=0.0, y=0.0, theta=0.0, v=20.0), (0.5, 0.01))

    @jax.jit
    @chex.assert_max_traces(n=1)
    def cost(p, s):
        return p.cost(s)

    chex.clear_trace_counter()
    for v_ref in (25, 25.0, np.float32(24.0), np.float64(23.0), np.array(22.0), jnp.asarray(21.0)):
        cost(ConstantSpeed(v_ref=v_ref), stage)  # a second trace raises


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: LaneKeep(weights=(1.0, 2.0, 3.0)), r"LaneKeep\.weights must have shape \(5,\)"),
        (lambda: ConstantSpeed(weights=(1.0, 2.0)), r"ConstantSpeed\.weights .*\(3,\)"),
        (lambda: AdaptiveCruise(weights=(1.0,)), r"AdaptiveCruise\.weights .*\(3,\)"),
        (lambda: LaneChange(n_gap=3, gap_x=[1.0, 2.0]), r"LaneChange\.gap_x .*\(3,\)"),
        (lambda: SurroundingVehicles(n_slots=2, active=[True]), r"active .*\(2,\)"),
        (lambda: SurroundingVehicles(axes=(8.0, 3.0, 1.0)), r"axes .*\(2,\)"),
        (lambda: SurroundingVehicles(shape="box"), r"ellipse.*euclidean"),
    ],
)
def test_bad_numbers_fail_at_construction_with_a_clear_message(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_structure_is_static_and_numbers_are_leaves():
    base = SurroundingVehicles(n_slots=3)
    same = SurroundingVehicles(n_slots=3, x=[1.0, 2.0, 3.0], active=[True, True, False])
    assert jax.tree.structure(base) == jax.tree.structure(same)
    for other in (
        SurroundingVehicles(n_slots=4),
        SurroundingVehicles(n_slots=3, name="pv2"),
        SurroundingVehicles(n_slots=3, shape="euclidean"),
    ):
        assert jax.tree.structure(base) != jax.tree.structure(other)

    leaves, treedef = jax.tree.flatten(same)
    back = jax.tree.unflatten(treedef, leaves)
    assert type(back) is SurroundingVehicles and back.n_slots == 3
    chex.assert_trees_all_equal(jax.tree.leaves(back), leaves)


def test_primitives_are_frozen():
    lk = LaneKeep()
    with pytest.raises(dataclasses.FrozenInstanceError):
        lk.y_ref = 3.0  # type: ignore[misc]
