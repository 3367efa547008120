"""examples/switcher_task_change.py: the public Switcher on a point mass, end to end."""

from __future__ import annotations


def test_task_change_is_assisted_then_an_impossible_one_is_rejected(load_example):
    ex = load_example("switcher_task_change")
    log = ex.main(num_samples=64, verbose=False)
    (t_b, name_b, word_b, n_b), (t_d, name_d, word_d, n_d) = log["events"]
    # B is infeasible at the start (2 m/s against its 1 m/s): assisted, then accepted.
    assert (name_b, word_b) == ("B", "accepted") and 1 <= n_b == t_b <= 15
    assert log["modes"][:t_b] == ["IOCP"] * t_b and log["modes"][t_b] == "TARGET"
    # The dock request is rejected after exactly n_max = 10 iOCP steps; B stays.
    assert (name_d, word_d, n_d, t_d) == ("dock", "rejected", 10, 60 + 10)
    assert log["modes"][60:70] == ["IOCP"] * 10 and log["modes"][70] == "PREV"
    assert log["task"] == "B"
    # While on B its limit held, it went through the door, not the wall, and arrived.
    assert max(log["speed"][t_b:60]) <= 1.0 + 0.05
    assert log["in_wall"] <= 0.0 and log["distance_to_b"] < 0.3
    assert log["compilations"] == 1  # the three tasks are one structure
