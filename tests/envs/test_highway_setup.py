"""The highway configuration's departures from Table I, each revertible alone, and the
scenario in which the NPCs see the ego as a follower with a target speed."""

from __future__ import annotations

import math

import pytest

from mpcbuilder.driving.envs.highway_setup import (
    LITERAL_PARTS,
    highway_builder,
    literal_parts,
)


def forms(builder):
    """What each of the eight departures from the paper is set to in ``builder``."""
    pen = builder.solver.params.penalty
    acc = builder.assigner.adaptive_cruise
    return {
        "indicator": pen.count,
        "shaping": float(pen.quadratic),
        "closing_speed": float(acc.brake_decel),
        "time_gap": (float(acc.d_acc), float(acc.time_gap)),
        "euclidean": builder.assigner.vehicles.shape,
        "braking_leader": (float(acc.leader_decel), builder.assigner.engage_at_safe_distance),
        "turned_bodies": builder.assigner.vehicles.heading,
        "iocp_margin": _margin(builder),
    }


def _margin(builder) -> float:
    # the switcher's weights are (rho_g, rho_h), with the margin beside them only if set
    w = builder.switcher.weights
    return float(w["margin"]) if isinstance(w, dict) else 0.0


TUNED = {
    "indicator": "each",
    "shaping": 1.0,
    "closing_speed": 4.0,
    "time_gap": (10.0, 1.0),
    "euclidean": "ellipse",
    "braking_leader": (4.0, True),
    "turned_bodies": "theta",
    "iocp_margin": 1.0,
}
LITERAL = {
    "indicator": "primitive",
    "shaping": 0.0,
    "closing_speed": math.inf,
    "time_gap": (20.0, 0.0),
    "euclidean": "euclidean",
    "braking_leader": (0.0, False),
    "turned_bodies": None,
    "iocp_margin": 0.0,
}


def test_tuned_and_literal_are_the_eight_forms_each_way():
    assert forms(highway_builder(num_samples=8)) == TUNED
    assert forms(highway_builder(num_samples=8, literal=True)) == LITERAL
    assert set(TUNED) == set(LITERAL_PARTS)


def test_explicit_acc_settings_win_over_the_literal_default():
    b = highway_builder(num_samples=8, literal=True, leader_decel=2.0, engage_at_safe_distance=True)
    assert forms(b)["braking_leader"] == (2.0, True)
    b = highway_builder(num_samples=8, leader_decel=0.0, engage_at_safe_distance=False)
    assert forms(b)["braking_leader"] == (0.0, False)
    b = highway_builder(num_samples=8, literal=True, turned_bodies=True, iocp_margin=0.5)
    assert (forms(b)["turned_bodies"], forms(b)["iocp_margin"]) == ("theta", 0.5)
    b = highway_builder(num_samples=8, turned_bodies=False, iocp_margin=0.0)
    assert (forms(b)["turned_bodies"], forms(b)["iocp_margin"]) == (None, 0.0)
    assert b.switcher.weights.shape == (2,)  # 0: Algorithm 1's (rho_g, rho_h), no margin leaf


@pytest.mark.parametrize("part", LITERAL_PARTS)
def test_each_part_reverts_alone(part):
    got = forms(highway_builder(num_samples=8, literal=(part,)))
    assert got == {**TUNED, part: LITERAL[part]}


def test_literal_parts_are_checked():
    assert literal_parts(False) == frozenset()
    assert literal_parts(True) == frozenset(LITERAL_PARTS)
    with pytest.raises(ValueError, match="unknown literal parts"):
        highway_builder(num_samples=8, literal=("shapping",))


def test_the_npcs_see_the_ego_brake_as_a_follower_only_with_a_target_speed():
    # MOBIL's safety test asks IDM how the ego would brake behind a car cutting in 15 m
    # ahead at the same speed. highway-env's continuous-action ego has no target speed:
    # v0 = not_zero(0) = 0.01 and a = 3 (1 - (25 / 0.01)^delta) - ..., beyond -1e13.
    # With the ego's target speed (30 m/s): the free term is 3 (1 - (25/30)^4) = 1.55,
    # the gap term -3 (d*/d)^2 with d* = 10 + 1.5 * 25 = 47.5 m, d = 15 m: -30.08.
    pytest.importorskip("highway_env")
    from highway_env.vehicle.behavior import IDMVehicle

    from mpcbuilder.driving.envs.highway import HighwayAdapter, HighwayConfig

    for target_speed, lo, hi in ((None, -math.inf, -1e13), (30.0, -28.6, -28.4)):
        adapter = HighwayAdapter(HighwayConfig(ego_target_speed=target_speed))
        adapter.reset(seed=3)
        env = adapter.unwrapped
        ego = env.vehicle
        npc = IDMVehicle(env.road, ego.position + [15.0, 0.0], ego.heading, ego.speed)
        npc.DELTA = 4.0  # the NPC's exponent is the one IDM uses for the prediction
        a = npc.acceleration(ego_vehicle=ego, front_vehicle=npc)
        assert lo < a < hi, (target_speed, a)
        adapter.close()
    with pytest.raises(ValueError, match="ego_target_speed"):
        HighwayConfig(ego_target_speed=0.0)


def test_the_bicycle_trig_reaches_the_builder_the_program_and_the_experiment_key():
    from benchmarks import paper_table
    from benchmarks.experiment.conditions import CONDITIONS, episode_specs
    from benchmarks.experiment.factories import make_builder
    from mpcbuilder.driving.closed_loop import controller

    assert highway_builder().composer.ego.trig == "xla"
    fast = highway_builder(trig="polynomial")
    assert fast.composer.ego.trig == "polynomial"
    assert controller(fast).templates.ego.trig == "polynomial"
    with pytest.raises(ValueError, match="trig must be one of"):
        highway_builder(trig="cordic")
    # The default leaves the builder's key as it was (rows run before the option stay
    # valid); the other method is in the key, and reaches the builder the worker makes.
    main = CONDITIONS["main"]
    (old,) = episode_specs([main], [100], ["mpcbuilder"])
    (new,) = episode_specs([main], [100], ["mpcbuilder"], trig="polynomial")
    assert "trig" not in old.builder and new.builder["trig"] == "polynomial"
    assert old.key != new.key
    assert make_builder(new).composer.ego.trig == "polynomial"
    assert make_builder(old).composer.ego.trig == "xla"
    from mpcbuilder.trig import METHODS

    assert [paper_table.parse_args(["--trig", m]).trig for m in METHODS] == list(METHODS)
    assert paper_table.parse_args([]).trig == "xla"
    with pytest.raises(SystemExit):
        paper_table.parse_args(["--trig", "cordic"])


def test_mppi_iterations_reach_the_solver_and_are_checked():
    assert highway_builder(num_samples=8).solver.params.iterations == 1  # the paper's
    assert highway_builder(num_samples=8, mppi_iterations=3).solver.params.iterations == 3
    for bad in (0, 2.0):
        with pytest.raises(ValueError, match="iterations"):
            highway_builder(num_samples=8, mppi_iterations=bad)
