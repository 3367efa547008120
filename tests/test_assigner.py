"""Primitive Assigner rules (paper Section V-A)."""

import numpy as np
import pytest

from mpcbuilder.driving import Command
from mpcbuilder.driving.assigner import HighwayAssigner
from mpcbuilder.driving.scene import Observation
from mpcbuilder.driving.tasks import Task, TaskRefused, resolve
from mpcbuilder.primitives import AdaptiveCruise, ConstantSpeed, LaneChange, LaneKeep

LANES = (0.0, 4.0, 8.0)


def obs_with(vehicles, ego=(0.0, 4.0, 0.0, 25.0)):
    return Observation(0.0, ego, np.asarray(vehicles, float).reshape(-1, 4), LANES)


@pytest.mark.parametrize(
    "gap, expected", [(39.9, AdaptiveCruise), (40.0, AdaptiveCruise), (40.1, ConstantSpeed)]
)
def test_cs_acc_switch_at_twice_d_acc(gap, expected):
    assigner = HighwayAssigner()  # d_acc = 20, time_gap = 0: the switch is at 40 m
    lon = assigner.longitudinal(obs_with([(gap, 4.0, 20.0, 0.0)]))
    assert type(lon) is expected
    if expected is AdaptiveCruise:
        assert float(lon.x_lead) == pytest.approx(gap)
        assert float(lon.v_lead) == pytest.approx(20.0)


def test_acc_switch_uses_speed_dependent_gap():
    assigner = HighwayAssigner(adaptive_cruise=AdaptiveCruise(d_acc=10.0, time_gap=1.0))
    # d_ref = 10 + 1.0 * 25 = 35 m, so ACC up to 70 m.
    assert type(assigner.longitudinal(obs_with([(69.0, 4.0, 20.0, 0.0)]))) is AdaptiveCruise
    assert type(assigner.longitudinal(obs_with([(71.0, 4.0, 20.0, 0.0)]))) is ConstantSpeed


def test_a_kept_lane_s_nearer_leader_is_the_acc_s_with_task_lane_leader():
    # The ego at y = 2.6, past the line (nearest lane 1) on its way back to lane 0, whose
    # leader is 8 m ahead; lane 1's is 28 m ahead.
    ego = (0.0, 2.6, -0.1, 25.0)
    obs = obs_with([(8.0, 0.0, 20.0, 0.0), (28.0, 4.0, 20.0, 0.0)], ego=ego)
    paper, kept = HighwayAssigner(), HighwayAssigner(task_lane_leader=True)
    assert float(paper.longitudinal(obs, Task.keep(0)).x_lead) == 28.0  # the ego's lane
    assert float(kept.longitudinal(obs, Task.keep(0)).x_lead) == 8.0
    assert kept.leader_lane(obs, Task.keep(0)) == 0
    # keeping the ego's lane, a lane change, no task: the ego's lane as before
    assert float(kept.longitudinal(obs, Task.keep(1)).x_lead) == 28.0
    assert float(kept.longitudinal(obs, Task(Command.LANE_RIGHT, 2, 1)).x_lead) == 28.0
    assert float(kept.longitudinal(obs).x_lead) == 28.0
    # the kept lane's leader farther ahead than the ego lane's: the ego lane's
    far = obs_with([(35.0, 0.0, 20.0, 0.0), (28.0, 4.0, 20.0, 0.0)], ego=ego)
    assert float(kept.longitudinal(far, Task.keep(0)).x_lead) == 28.0
    # no leader in the ego's lane: the kept lane's
    alone = obs_with([(8.0, 0.0, 20.0, 0.0)], ego=ego)
    assert type(paper.longitudinal(alone, Task.keep(0))) is ConstantSpeed
    assert float(kept.longitudinal(alone, Task.keep(0)).x_lead) == 8.0
    assert float(kept.assign(Task.keep(0), alone).longitudinal.x_lead) == 8.0


def test_leader_must_be_ahead_in_the_ego_lane():
    assigner = HighwayAssigner()
    # Behind the ego, and ahead but in the next lane: neither is a leader.
    lon = assigner.longitudinal(obs_with([(-10.0, 4.0, 30.0, 0.0), (10.0, 0.0, 20.0, 0.0)]))
    assert type(lon) is ConstantSpeed


def test_no_lane_left_of_lane_zero_and_right_of_last():
    with pytest.raises(TaskRefused, match="no lane to the left"):
        resolve(Command.LANE_LEFT, 0, 3)
    with pytest.raises(TaskRefused, match="no lane to the right"):
        resolve(Command.LANE_RIGHT, 2, 3)
    with pytest.raises(TaskRefused):
        resolve(Command.FASTER, 1, 3)
    assert resolve(Command.LANE_LEFT, 1, 3) == Task(Command.LANE_LEFT, 0, 1)
    assert resolve(Command.IDLE, 2, 3) == Task.keep(2)


@pytest.mark.parametrize("n_vehicles", [0, 3, 10])
def test_slot_filling_and_mask(n_vehicles):
    rng = np.random.default_rng(n_vehicles)
    veh = np.c_[
        rng.uniform(-40, 40, n_vehicles),
        rng.choice(LANES, n_vehicles),
        rng.uniform(20, 25, n_vehicles),
        np.zeros(n_vehicles),
    ]
    pv = HighwayAssigner().safety(obs_with(veh))
    assert pv.n_slots == 6
    active = np.asarray(pv.active)
    assert active.sum() == min(n_vehicles, 6)
    assert active[: active.sum()].all() and not active[active.sum() :].any()  # packed first
    if n_vehicles:
        d = np.hypot(veh[:, 0], veh[:, 1] - 4.0)
        nearest = np.sort(d)[: min(n_vehicles, 6)]
        got = np.hypot(np.asarray(pv.x)[active], np.asarray(pv.y)[active] - 4.0)
        np.testing.assert_allclose(got, nearest, rtol=1e-5)  # the nearest, nearest first


def test_vehicles_beyond_perception_range_are_ignored():
    pv = HighwayAssigner(perception_range=50.0).safety(
        obs_with([(49.0, 4.0, 20, 0), (51.0, 4.0, 20, 0)])
    )
    assert np.asarray(pv.active).sum() == 1


def test_lateral_primitive_per_task():
    veh = [(12.0, 0.0, 24.0, 0.0), (-9.0, 0.0, 26.0, 0.0), (30.0, 0.0, 20.0, 0.0)]
    assigner = HighwayAssigner()
    o = obs_with(veh)
    lk = assigner.lateral(Task.keep(1), o)
    assert isinstance(lk, LaneKeep) and float(lk.y_ref) == 4.0
    lc = assigner.lateral(Task(Command.LANE_LEFT, 0, 1), o)
    assert isinstance(lc, LaneChange) and float(lc.y_ref) == 0.0
    # Gap vehicles: the target lane's leader (x = 12) and follower (x = -9).
    np.testing.assert_allclose(np.asarray(lc.gap_x), [12.0, -9.0])
    np.testing.assert_allclose(np.asarray(lc.gap_v), [24.0, 26.0])
    assert np.asarray(lc.gap_active).all()
    lc_empty = assigner.lateral(Task(Command.LANE_RIGHT, 2, 1), o)
    assert not np.asarray(lc_empty.gap_active).any()


def test_assignment_structure_does_not_depend_on_traffic():
    import jax

    assigner = HighwayAssigner()
    a = assigner.assign(Task.keep(1), obs_with([]))
    b = assigner.assign(Task.keep(1), obs_with([(60.0, 8.0, 20, 0)] * 4))
    assert jax.tree.structure(a.safety) == jax.tree.structure(b.safety)
