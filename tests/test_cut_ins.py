"""The cut-in count of benchmarks/cut_ins.py, by hand."""

from __future__ import annotations

from benchmarks.cut_ins import count_cut_ins


def test_only_vehicles_entering_the_ego_lane_close_ahead_count():
    before = {1: 0, 2: 0, 3: 1, 4: 2, 5: 1}
    now = {
        1: (1, 12.0),  # lane 0 -> 1 (the ego's), 12 m ahead: a cut-in
        2: (1, -8.0),  # lane 0 -> 1 but behind the ego: not ahead
        3: (1, 5.0),  # already in lane 1: no lane change
        4: (1, 45.0),  # lane 2 -> 1, but 45 m ahead: beyond 30 m
        5: (0, 3.0),  # left the ego's lane
        6: (1, 2.0),  # new this step (spawned or first seen): not a cut-in
    }
    assert count_cut_ins(before, now, ego_lane=1) == 1
    assert count_cut_ins(before, now, ego_lane=1, ahead_m=50.0) == 2  # vehicle 4 too
    assert count_cut_ins(before, now, ego_lane=0) == 1  # vehicle 5: lane 1 -> 0, 3 m ahead
