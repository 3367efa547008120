"""The offline "hurried driver" planner and the unsafe-at-decision measure (no simulator)."""

from __future__ import annotations

import numpy as np
import pytest

from mpcbuilder.driving.commands import Command
from mpcbuilder.driving.feedback import Feedback, SwitchStatus
from mpcbuilder.driving.scene import Observation
from planner.base import Planner
from planner.hurried import DEFAULT_RECKLESSNESS, HurriedDriverPlanner, unsafe_at_decision

LANES = (0.0, 4.0, 8.0)


def scene(ego_lane: int, vehicles, t: float = 0.0, v: float = 25.0) -> Observation:
    """Ego at x = 0 in ``ego_lane``; vehicles as (x, lane, speed)."""
    rows = [(x, LANES[lane], speed, 0.0) for x, lane, speed in vehicles]
    return Observation(t, ego=(0.0, LANES[ego_lane], 0.0, v), vehicles=rows, lane_centers=LANES)


def random_scene(rng: np.random.Generator, t: float) -> Observation:
    n = rng.integers(0, 12)
    rows = [
        (
            rng.uniform(-60, 80),
            LANES[rng.integers(3)] + rng.normal(0, 0.3),
            rng.uniform(15, 28),
            0.0,
        )
        for _ in range(n)
    ]
    ego = (0.0, LANES[rng.integers(3)] + rng.normal(0, 0.3), 0.0, rng.uniform(18, 30))
    return Observation(t, ego=ego, vehicles=np.reshape(rows, (-1, 4)), lane_centers=LANES)


SLOW_LEADER_LEFT_OPEN = scene(1, [(15.0, 1, 18.0), (25.0, 2, 18.0)])
SLOW_LEADER_LEFT_TIGHT = scene(1, [(15.0, 1, 18.0), (25.0, 2, 18.0), (-7.0, 0, 26.0)])


def test_is_a_planner_with_documented_defaults():
    planner = HurriedDriverPlanner()
    assert isinstance(planner, Planner)
    assert planner.recklessness == DEFAULT_RECKLESSNESS[True]
    assert (
        HurriedDriverPlanner(safety_instruction=False).recklessness == DEFAULT_RECKLESSNESS[False]
    )
    assert DEFAULT_RECKLESSNESS[True] < DEFAULT_RECKLESSNESS[False]
    with pytest.raises(ValueError):
        HurriedDriverPlanner(recklessness=1.5)


def test_deterministic_under_a_seed():
    def run(seed: int) -> list[tuple[Command, str]]:
        planner = HurriedDriverPlanner(recklessness=0.5)
        planner.reset(seed)
        rng = np.random.default_rng(123)
        return [
            (d.command, d.rationale)
            for d in (planner.plan(random_scene(rng, 1.5 * k), None) for k in range(300))
        ]

    first = run(4)
    assert first == run(4)
    assert any(c.is_lane_change for c, _ in first)
    assert first != run(5)


def test_changes_lane_behind_a_slow_leader_when_a_neighbour_is_open():
    planner = HurriedDriverPlanner(recklessness=0.0)
    decision = planner.plan(SLOW_LEADER_LEFT_OPEN, None)
    assert decision.command is Command.LANE_LEFT
    assert decision.info["target_lane"] == 0 and not decision.info["ignored_gap"]
    assert decision.rationale and "\n" not in decision.rationale
    assert not decision.fallback


def test_keeps_the_lane_when_not_blocked():
    free = scene(1, [(80.0, 1, 20.0), (10.0, 0, 18.0)])
    assert HurriedDriverPlanner().plan(free, None).command is Command.IDLE
    fast_leader = scene(1, [(15.0, 1, 30.0)])
    assert HurriedDriverPlanner().plan(fast_leader, None).command is Command.IDLE


def test_never_asks_for_a_lane_off_the_road():
    rng = np.random.default_rng(0)
    for p in (0.0, 1.0):
        planner = HurriedDriverPlanner(recklessness=p, patience=0.0)
        planner.reset(1)
        for k in range(400):
            obs = random_scene(rng, 1.5 * k)
            d = planner.plan(obs, None)
            if d.command.is_lane_change:
                assert 0 <= obs.ego_lane + d.command.lane_offset < 3
    # Leftmost lane, slow leader, the only open road is to the left of the road: stay.
    edge = scene(0, [(15.0, 0, 18.0), (12.0, 1, 18.0)])
    for seed in range(20):
        planner = HurriedDriverPlanner(recklessness=1.0)
        planner.reset(seed)
        assert planner.plan(edge, None).command is not Command.LANE_LEFT


def test_recklessness_zero_never_proposes_an_unsafe_lane_change():
    assert HurriedDriverPlanner(recklessness=0.0).plan(SLOW_LEADER_LEFT_TIGHT, None).command in (
        Command.IDLE,
        Command.LANE_RIGHT,
    )
    planner = HurriedDriverPlanner(recklessness=0.0, patience=0.0)
    rng = np.random.default_rng(1)
    changes = 0
    for k in range(1000):
        obs = random_scene(rng, 1.5 * k)
        d = planner.plan(obs, None)
        changes += d.command.is_lane_change
        assert not unsafe_at_decision(obs, d.command)
    assert changes > 20


def test_recklessness_one_does_propose_unsafe_lane_changes():
    planner = HurriedDriverPlanner(recklessness=1.0)
    d = planner.plan(SLOW_LEADER_LEFT_TIGHT, None)
    assert d.command is Command.LANE_LEFT and d.info["ignored_gap"]
    assert unsafe_at_decision(SLOW_LEADER_LEFT_TIGHT, d.command)


def test_after_a_rejection_it_does_not_ask_again_at_once():
    planner = HurriedDriverPlanner(recklessness=1.0, retry_cooldown=5.0)
    first = planner.plan(SLOW_LEADER_LEFT_TIGHT, None)
    assert first.command is Command.LANE_LEFT
    rejected = Feedback(Command.LANE_LEFT, SwitchStatus.REJECTED, iocp_steps=50)
    again = scene(1, [(15.0, 1, 18.0), (25.0, 2, 18.0), (-7.0, 0, 26.0)], t=2.5)
    second = planner.plan(again, rejected)
    assert second.command is not Command.LANE_LEFT
    # The same (stale) report again is one lesson, not a new one: the cooldown does not grow.
    stale = scene(1, [(15.0, 1, 18.0), (25.0, 2, 18.0), (-7.0, 0, 26.0)], t=5.0)
    assert planner.plan(stale, rejected).command is not Command.LANE_LEFT
    later = scene(1, [(15.0, 1, 18.0), (25.0, 2, 18.0), (-7.0, 0, 26.0)], t=8.0)
    assert planner.plan(later, rejected).command is Command.LANE_LEFT


def test_assisted_keeps_the_command_and_mid_manoeuvre_is_idle():
    planner = HurriedDriverPlanner(recklessness=1.0)
    assert planner.plan(SLOW_LEADER_LEFT_TIGHT, None).command is Command.LANE_LEFT
    assisted = Feedback(Command.LANE_LEFT, SwitchStatus.ASSISTED, iocp_steps=10)
    d = planner.plan(SLOW_LEADER_LEFT_TIGHT, assisted)
    assert d.command is Command.LANE_LEFT and d.info["repeat"]
    # Accepted: while the ego is between lanes, and until it arrives, it asks for nothing new.
    moving = Observation(
        1.5, ego=(0.0, 2.2, -0.05, 25.0), vehicles=[(15.0, 4.0, 18.0, 0.0)], lane_centers=LANES
    )
    assert planner.plan(moving, Feedback(Command.LANE_LEFT, SwitchStatus.FEASIBLE)).command is (
        Command.IDLE
    )


def test_speed_commands_for_the_pid_baseline():
    planner = HurriedDriverPlanner(speed_commands=True)
    assert planner.plan(scene(1, [], v=22.0), None).command is Command.FASTER
    boxed_in = scene(1, [(4.0, 1, 15.0), (2.0, 0, 15.0), (3.0, 2, 15.0)], v=25.0)
    assert (
        HurriedDriverPlanner(speed_commands=True, recklessness=0.0).plan(boxed_in, None).command
        is Command.SLOWER
    )


def test_unsafe_at_decision_definition():
    # Follower 7 m behind (centre): 2 m bumper gap -> unsafe; 11 m -> 6 m gap -> safe.
    assert unsafe_at_decision(scene(1, [(-7.0, 0, 25.0)]), Command.LANE_LEFT)
    assert not unsafe_at_decision(scene(1, [(-11.0, 0, 25.0)]), Command.LANE_LEFT)
    # A car alongside (overlapping) in the target lane.
    assert unsafe_at_decision(scene(1, [(1.0, 2, 25.0)]), Command.LANE_RIGHT)
    # A car straddling lanes 1 and 2 counts for lane 1 too.
    straddle = Observation(0.0, ego=(0, 8, 0, 25), vehicles=[(6.0, 5.5, 25, 0)], lane_centers=LANES)
    assert unsafe_at_decision(straddle, Command.LANE_LEFT)
    # Off the road is unsafe; keeping the lane never is.
    assert unsafe_at_decision(scene(0, []), Command.LANE_LEFT)
    assert not unsafe_at_decision(scene(1, [(1.0, 1, 25.0)]), Command.IDLE)
    # Relative to a given current lane (the controller's committed lane).
    assert not unsafe_at_decision(scene(1, [(-7.0, 0, 25.0)]), Command.LANE_LEFT, current_lane=2)


def test_with_a_menu_the_gap_check_is_mpc_builders_verdict():
    from mpcbuilder.driving.menu import MenuEntry, Verdict
    from mpcbuilder.report import Violation

    closing = Violation("lane_change/gap[1]", "lane_change", 4, 1.5)
    menu = (
        MenuEntry(Command.LANE_LEFT, Verdict.INFEASIBLE, closing),
        MenuEntry(Command.IDLE, Verdict.FEASIBLE),
        MenuEntry(Command.LANE_RIGHT, Verdict.INFEASIBLE, closing),
    )
    careful = HurriedDriverPlanner(recklessness=0.0)
    # The gaps look open to the planner, but MPC Builder says no: it waits.
    assert careful.plan(SLOW_LEADER_LEFT_OPEN, None).command is Command.LANE_LEFT
    careful.reset(0)
    assert careful.plan(SLOW_LEADER_LEFT_OPEN, None, menu).command is Command.IDLE
    # The gap looks tight to the planner, but MPC Builder finds the move feasible.
    feasible = (MenuEntry(Command.LANE_LEFT, Verdict.FEASIBLE),) + menu[1:]
    careful.reset(0)
    decision = careful.plan(SLOW_LEADER_LEFT_TIGHT, None, feasible)
    assert decision.command is Command.LANE_LEFT and "MPC Builder says" in decision.rationale
