"""The clearance between bodies (``envs.clearance``), on scenes worked out by hand."""

from __future__ import annotations

import math

import pytest

from mpcbuilder.driving.envs.clearance import body_clearance, half_extents
from mpcbuilder.driving.scene import Observation

LANES = (0.0, 4.0, 8.0)
EGO = (0.0, 4.0, 0.0, 25.0)  # lane 1, straight, 25 m/s


def clearance(rows, ego=EGO):
    return body_clearance(Observation(0.0, ego=ego, vehicles=rows, lane_centers=LANES))


def test_no_car_no_figure():
    assert clearance([]) == (math.inf, math.inf)


def test_a_leader_in_the_path():
    # 12 m ahead: 12 - 2.5 - 2.5 = 7 m between the bumpers, closing at 25 - 20 = 5 m/s
    assert clearance([(12.0, 4.0, 20.0, 0.0)]) == (7.0, 1.4)


def test_a_car_alongside_is_a_lateral_clearance_not_a_negative_gap():
    # 3 m ahead, 3.5 m aside: the boxes overlap along x (3 < 5), 3.5 - 1 - 1 = 1.5 m aside;
    # not in the path, so no TTC although it is level with the ego
    assert clearance([(3.0, 7.5, 25.0, 0.0)]) == (1.5, math.inf)


def test_a_car_diagonally_away_is_the_corner_distance():
    # 10 m ahead, 3 m aside: 10 - 5 = 5 along x, 3 - 2 = 1 along y: sqrt(26)
    d, ttc = clearance([(10.0, 7.0, 20.0, 0.0)])
    assert d == pytest.approx(math.sqrt(26.0)) and ttc == math.inf


def test_overlapping_boxes_give_the_penetration_depth_and_ttc_zero():
    # 2 m ahead, 0.5 m aside: -3 along x, -1.5 along y: the larger, -1.5
    assert clearance([(2.0, 4.5, 25.0, 0.0)]) == (-1.5, 0.0)


def test_a_follower_closing_from_behind():
    # 10 m behind at 30 m/s: 5 m between bumpers closing at 5 m/s; a slower one opens
    assert clearance([(-10.0, 4.0, 30.0, 0.0)]) == (5.0, 1.0)
    assert clearance([(-10.0, 4.0, 20.0, 0.0)]) == (5.0, math.inf)


def test_the_nearest_car_and_the_soonest_collision_may_be_different_cars():
    # the car alongside is nearest (1.5 m), the leader 30 m ahead closes in 25 / 10 s
    rows = [(3.0, 7.5, 25.0, 0.0), (30.0, 4.0, 15.0, 0.0)]
    assert clearance(rows) == (1.5, 2.5)


def test_turned_bodies_grow_their_boxes():
    # heading with sin 0.6, cos 0.8: half-extents 2.5 * 0.8 + 1 * 0.6 = 2.6 along x and
    # 2.5 * 0.6 + 1 * 0.8 = 2.3 along y
    theta = math.asin(0.6)
    hx, hy = half_extents(theta)
    assert (float(hx), float(hy)) == pytest.approx((2.6, 2.3))
    # the turned ego and a car standing still (heading 0) 5 m aside: 5 - 2.3 - 1 = 1.7
    d, _ = clearance([(0.0, 9.0, 0.0, 0.0)], ego=(0.0, 4.0, theta, 25.0))
    assert d == pytest.approx(1.7)
    # a car moving along (vx, vy) = (20, 15) is turned by the same angle: 5 - 1 - 2.3
    d, _ = clearance([(0.0, 9.0, 20.0, 15.0)])
    assert d == pytest.approx(1.7)
