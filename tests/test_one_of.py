"""OneOf: a task switch as a number. The chosen option contributes exactly what it
contributes alone; the others are satisfied; a new index never recompiles."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpcbuilder import MPPI, OCP, CompositionError, OneOf, Penalty, check_feasibility
from mpcbuilder.primitives import (
    AdaptiveCruise,
    ConstantSpeed,
    KinematicBicycle,
    LaneChange,
    LaneKeep,
)

H = 10
X0 = {"x": 0.0, "y": 0.4, "theta": 0.02, "v": 24.0}
# LaneChange into lane 0 with a car 6 m ahead in it: infeasible (gap); ACC behind a car 11 m
# ahead at 20 m/s: its d_safe (10 m + 4^2 / 8 m) is violated
LANE_CHANGE = LaneChange(
    y_ref=4.0,
    gap_x=np.array([6.0, -40.0]),
    gap_v=np.array([24.0, 24.0]),
    gap_active=np.array([True, True]),
)
ACC = AdaptiveCruise(x_lead=11.0, v_lead=20.0, brake_decel=4.0)
OPTIONS = ((LaneKeep(y_ref=0.0), LANE_CHANGE), (ConstantSpeed(v_ref=30.0), ACC))


def ocp_of(lateral, longitudinal):
    return OCP(KinematicBicycle() + lateral + longitudinal, horizon=H)


def chosen(i, j):
    lat = OneOf(OPTIONS[0], index=i, name="lateral")
    lon = OneOf(OPTIONS[1], index=j, name="longitudinal")
    return ocp_of(lat, lon)


US = jnp.stack([jnp.linspace(-1.0, 1.0, H), jnp.linspace(0.05, -0.05, H)], axis=1)


@pytest.mark.parametrize("i, j", [(0, 0), (0, 1), (1, 0), (1, 1)])
def test_the_chosen_option_is_the_option_alone(i, j):
    alone, one_of = ocp_of(OPTIONS[0][i], OPTIONS[1][j]), chosen(i, j)
    a, b = alone.rollout(X0, US), one_of.rollout(X0, US)
    np.testing.assert_allclose(a.cost, b.cost, rtol=1e-6)
    np.testing.assert_array_equal(a.states["y"], b.states["y"])
    # the inactive options' constraints are satisfied; the active ones equal the alone ones
    assert np.all(np.isneginf(np.setdiff1d(b.g, a.g)))
    np.testing.assert_array_equal(np.sort(a.g[np.isfinite(a.g)]), np.sort(b.g[np.isfinite(b.g)]))
    for penalty in (Penalty(), Penalty(count="primitive"), Penalty(quadratic=1.0)):
        np.testing.assert_allclose(
            alone.mppi_cost(X0, US, penalty=penalty),
            one_of.mppi_cost(X0, US, penalty=penalty),
            rtol=1e-6,
        )
    fa, fb = (check_feasibility(o, X0, US) for o in (alone, one_of))
    assert bool(fa.feasible) == bool(fb.feasible)
    np.testing.assert_allclose(fa.excess, fb.excess, rtol=1e-6)
    np.testing.assert_allclose(fa.amount, fb.amount, rtol=1e-6)
    if not bool(fb.feasible):  # the report names the option's constraint, under its OneOf
        name = fb.violation(one_of).constraint
        assert name.split("/")[0] in ("lateral", "longitudinal")
        assert name.split("/", 2)[2] == fa.violation(alone).constraint.split("/", 1)[1]


def test_the_scene_is_infeasible_where_it_should_be():
    # guards the test above: both infeasible options are infeasible alone
    assert not bool(check_feasibility(ocp_of(*OPTIONS[0][:1], ACC), X0, US).feasible)
    assert not bool(check_feasibility(ocp_of(LANE_CHANGE, OPTIONS[1][0]), X0, US).feasible)
    assert bool(check_feasibility(ocp_of(OPTIONS[0][0], OPTIONS[1][0]), X0, US).feasible)


def test_mppi_solves_the_chosen_option_as_the_option_alone():
    solver = MPPI(num_samples=64)
    for i, j in ((0, 0), (1, 1)):
        alone, one_of = ocp_of(OPTIONS[0][i], OPTIONS[1][j]), chosen(i, j)
        ra, _ = solver.step(alone, solver.init(alone, key=3), X0)
        rb, _ = solver.step(one_of, solver.init(one_of, key=3), X0)
        np.testing.assert_allclose(ra.u, rb.u, rtol=1e-5, atol=1e-6)


def test_a_new_index_never_recompiles_and_vmaps():
    solver = MPPI(num_samples=32)
    state = solver.init(chosen(0, 0))
    for i, j in ((0, 0), (1, 0), (0, 1), (1, 1)):
        solver.step(chosen(i, j), state, X0)
    assert solver.compilations == 1

    def cost(i, j):
        return chosen(i, j).total_cost(X0, US)

    batched = jax.vmap(cost)(jnp.array([0, 1, 0, 1]), jnp.array([0, 0, 1, 1]))
    one_by_one = [cost(i, j) for i, j in ((0, 0), (1, 0), (0, 1), (1, 1))]
    np.testing.assert_allclose(batched, one_by_one, rtol=1e-6)
    assert len(set(np.round(np.asarray(batched), 3))) == 4  # four different tasks


def test_out_of_range_means_no_option():
    none = ocp_of(OneOf(OPTIONS[0], index=2, name="lateral"), ConstantSpeed(v_ref=30.0))
    plain = OCP(KinematicBicycle() + ConstantSpeed(v_ref=30.0), horizon=H)
    np.testing.assert_allclose(none.total_cost(X0, US), plain.total_cost(X0, US), rtol=1e-6)


def test_refusals():
    with pytest.raises(CompositionError, match="at least one"):
        OneOf(())
    with pytest.raises(CompositionError, match="same states"):
        OneOf((KinematicBicycle(), LaneKeep()))
    with pytest.raises(TypeError, match="integer"):
        OneOf(OPTIONS[0], index=1.0)
    lat = OneOf(OPTIONS[0], index=1)
    assert dataclasses.replace(lat, index=0).index.dtype == np.int32


def test_gradient_solvers_see_the_option_alone_too():
    # the inactive constraints are -inf: their penalty and its gradient must be exactly 0
    from mpcbuilder import Shooting

    solver = Shooting(num_iters=5)
    alone, one_of = ocp_of(LANE_CHANGE, ACC), chosen(1, 1)
    ra, _ = solver.step(alone, solver.init(alone), X0)
    rb, _ = solver.step(one_of, solver.init(one_of), X0)
    assert np.all(np.isfinite(rb.u))
    np.testing.assert_allclose(ra.u, rb.u, rtol=1e-5, atol=1e-6)


def test_the_benchmark_times_the_same_task_in_both_structures():
    from benchmarks.one_of_step import structures, time_steps
    from benchmarks.problem import paper_problem

    p = paper_problem()
    per_structure, one = structures(p)
    us = jnp.zeros((p.ocp.horizon, 2))
    np.testing.assert_allclose(
        per_structure.mppi_cost(p.x0, us), one.mppi_cost(p.x0, us), rtol=1e-6
    )
    times = time_steps(samples=32, rounds=2, steps=2)
    assert {k: len(v) for k, v in times.items()} == {"per_structure": 2, "one_of": 2}
    assert all(t > 0 for v in times.values() for t in v)
