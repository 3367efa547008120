"""The iOCP trace's reachability proxy, its table and its paired comparison, by hand."""

from __future__ import annotations

import numpy as np

from benchmarks.iocp_report import compare, table
from benchmarks.iocp_trace import openable
from mpcbuilder.primitives import AdaptiveCruise

ON = np.array([True])


def test_a_follower_5_m_too_close_at_the_same_speed_is_openable_by_accelerating():
    # rear car 5 m behind (centres), same 20 m/s, d_safe = 10: the ego needs 5 m more.
    # At 5 m/s² the lead over it grows by 0.5·5·t², 5 m at t = 1.41 s < t_max = 2.5 s,
    # and keeps growing afterwards (the ego is then faster).
    assert openable(np.array([-5.0]), np.array([20.0]), ON, 20.0, 10.0, 2.5, 1.0)


def test_a_window_narrower_than_two_safety_distances_is_not_openable():
    # leader 5 m ahead and follower 5 m behind, both at the ego's speed: the window
    # [x_r + 10, x_f - 10] = [5, -5] is empty whatever the ego does.
    gap_x, gap_v = np.array([5.0, -5.0]), np.array([20.0, 20.0])
    assert not openable(gap_x, gap_v, np.array([True, True]), 20.0, 10.0, 2.5, 1.0)
    # the same leader alone is openable: brake 5 m back (0.5·5·t² = 5 at 1.41 s)
    assert openable(gap_x, gap_v, np.array([True, False]), 20.0, 10.0, 2.5, 1.0)


def test_too_little_time_to_open_the_gap():
    # 5 m to make up at most 5 m/s²: by t_max = 0.5 s only 0.5·5·0.25 = 0.625 m.
    assert not openable(np.array([-5.0]), np.array([20.0]), ON, 20.0, 10.0, 0.5, 1.0)


def test_an_own_lane_leader_too_close_holds_the_ego_back_from_the_gap():
    # The follower of the first test (5 m to make up), and a leader in the ego's own lane
    # at its speed whose ACC safety distance is 10 m (no closing-speed margin): 12 m ahead,
    # the ego may gain only 2 m on it before the switch, so the 5 m the gap needs are out
    # of reach; 16 m ahead leaves 6 m, and the gap opens as without the leader.
    follower = (np.array([-5.0]), np.array([20.0]), ON, 20.0, 10.0, 2.5, 1.0)
    near = AdaptiveCruise(x_lead=12.0, v_lead=20.0, d_safe_acc=10.0)
    assert not openable(*follower, leader=near)
    assert openable(*follower, leader=AdaptiveCruise(x_lead=16.0, v_lead=20.0, d_safe_acc=10.0))
    # a closing-speed margin takes room too: gaining 5 m within 2.5 s needs a closing speed
    # c of at least 2 m/s (the gain is at most 2.5 c), which at brake_decel = 1 costs
    # c² / 2 >= 2 m more: 7 m of the 6 the leader 16 m ahead leaves
    braking = AdaptiveCruise(x_lead=16.0, v_lead=20.0, d_safe_acc=10.0, brake_decel=1.0)
    assert not openable(*follower, leader=braking)


def test_a_leader_already_too_close_is_not_made_worse():
    # Already inside its safety distance (8 m ahead, d_safe 10): braking back to the
    # follower's side is allowed (it does not bring the ego closer to the leader), while
    # gaining on the leader is not.
    behind = (np.array([5.0]), np.array([20.0]), ON, 20.0, 10.0, 2.5, 1.0)  # a car 5 m ahead
    leader = AdaptiveCruise(x_lead=8.0, v_lead=20.0, d_safe_acc=10.0)
    assert openable(*behind, leader=leader)  # brake 5 m back: away from the leader too
    ahead = (np.array([-5.0]), np.array([20.0]), ON, 20.0, 10.0, 2.5, 1.0)
    assert not openable(*ahead, leader=leader)


def _episode(seed, distance, assisted, rejected, cls):
    trace = [{"status": "assisted", "iocp_steps": 50, "amount": 0.5, "own_front_gap": 12.0}]
    return {
        "seed": seed,
        "options": {"n_max": 50},
        "stats": {"lane_change_requests": 3, "assisted": assisted, "rejected": rejected},
        "metrics": {
            "travel_distance_m": distance,
            "assisted": assisted,
            "rejected": rejected,
            "collision": False,
            "lane_changes_executed": 2,
            "safe_lane_changes": 2,
            "min_front_gap_m": 8.0,
            "min_ttc_s": 3.0,
        },
        "requests": [{"cls": cls, "openable": True, "trace": trace}],
    }


def test_table_counts_the_classes_and_compare_pairs_the_seeds():
    base = [_episode(1, 900.0, 0, 1, "iOCP too weak"), _episode(2, 880.0, 1, 0, "assisted")]
    other = [_episode(2, 890.0, 1, 0, "assisted"), _episode(1, 920.0, 1, 0, "assisted")]
    md = table(base)
    assert "6 lane-change requests, 1 assisted, 1 rejected; 2 were infeasible" in md
    # hand-built traces carry no verdict of the second proxy: "–"
    assert "| iOCP too weak | 1 | 1/1 | – | 50.0 | 0.50 m |" in md
    held = _episode(3, 900.0, 0, 1, "held back by the own-lane leader")
    held["requests"][0]["openable_behind_leader"] = False
    assert "| held back by the own-lane leader | 1 | 1/1 | 0/1 | 50.0 | 0.50 m |" in table([held])
    out = compare(base, other)
    assert "| assisted | 1 | 2 |" in out and "| rejected | 1 | 0 |" in out
    # paired differences: seed 1 +20 m, seed 2 +10 m -> mean +15 m
    assert "+15.0 m" in out
    assert "| safe lane changes | 4/4 (100.0 %" in out
