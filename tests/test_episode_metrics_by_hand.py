"""Episode metrics on hand-built episodes, every answer worked out by hand (issue #14).

Nothing here recomputes an expected value with the project's own gap or metric functions:
the scenes are written out as numbers, and each expected count is derived in a comment.

Conventions of all scenes: lanes at y = 0, 4, 8 (4 m wide, lane 0 the leftmost), 20 Hz
(dt = 0.05 s), every car at 25 m/s, the ego at ``x_k = 1.25 k``. A car *belongs to* a lane
for the metric when ``|y_car - y_lane| <= 3`` (body overlap), for the controller when its
nearest lane centre is that lane (``|y_car - y_lane| < 2``). Bumper gap = centre distance
minus 5 m. The ego is *settled* in a lane when ``|y - y_lane| <= 0.5``.

The scene of the two closed loops (cars at fixed offsets ``dx`` from the ego):

* C at ``(dx, y) = (-12, 4.0)``: lane 1 only, for both definitions; rear gap 12 - 5 = 7.
* D at ``(+7, 6.1)``: 2.1 m off lane 1's centre and 1.9 m off lane 2's. The metric puts
  it in lanes 1 and 2 (2.1 <= 3, 1.9 <= 3); the controller in lane 2 only. Front gap
  7 - 5 = 2.
* A at ``(+55, 0.0)``: lane 0 only; front gap 55 - 5 = 50.

So, (front, rear) per lane, metric | controller:
  lane 0: (50, inf) | (50, inf);  lane 1: (2, 7) | (inf, 7);  lane 2: (2, inf) | (2, inf).
Lane 1 is unsafe (< 5 m) for the metric (front 2) and safe for the controller (min 7).
"""

from __future__ import annotations

import math
import types

import jax.numpy as jnp
import numpy as np
import pytest

from mpcbuilder.driving.commands import Command
from mpcbuilder.driving.envs.episode import DecisionRecord, EpisodeLog, LoopConfig, run_episode
from mpcbuilder.driving.envs.highway import StepInfo
from mpcbuilder.driving.envs.metrics import summarize
from mpcbuilder.driving.scene import Observation
from mpcbuilder.primitives import AdaptiveCruise
from mpcbuilder.stage import Stage
from planner.base import Decision

LANES = np.array([0.0, 4.0, 8.0])
DT = 0.05
INF = math.inf
CARS = ((-12.0, 4.0), (7.0, 6.1), (55.0, 0.0))  # C, D, A: (dx, y), all at 25 m/s


# ----------------------------------------------------------------------------------------
# A scripted stand-in for highway-env and a scripted planner
# ----------------------------------------------------------------------------------------


class ScriptedAdapter:
    """Observation k is the hand-written scene at step k, whatever the controls.

    ``target_lanes[k]`` is highway-env's target lane (``target_lane_index[2]``) after step
    k, written by hand for the PID runs (at reset: ``target_lane_at_reset``).
    """

    def __init__(self, ys, discrete, target_lanes=None, target_lane_at_reset=None):
        self.ys = list(ys)
        self.config = types.SimpleNamespace(discrete=discrete)
        self.dt = DT
        self.n_steps = len(self.ys) - 1
        self.seed = None
        self.target_lanes = target_lanes
        vehicle = types.SimpleNamespace(target_lane_index=("a", "b", target_lane_at_reset))
        self.unwrapped = types.SimpleNamespace(vehicle=vehicle)
        self._k = 0

    def scene(self, k: int) -> Observation:
        x = 1.25 * k
        cars = [(x + dx, y, 25.0, 0.0) for dx, y in CARS]
        return Observation(DT * k, (x, self.ys[k], 0.0, 25.0), cars, LANES)

    def reset(self, seed=None):
        self.seed, self._k = seed, 0
        return self.scene(0)

    def observe(self, image=None):
        return self.scene(self._k)

    def _advance(self):
        if self.target_lanes is not None:
            lane = self.target_lanes[self._k]
            self.unwrapped.vehicle.target_lane_index = ("a", "b", lane)
        self._k += 1
        done = self._k >= self.n_steps
        info = StepInfo(DT * self._k, self._k, False, False, False, done, applied=(0.0, 0.0))
        return self.scene(self._k), info

    def step(self, a, delta):
        return self._advance()

    def step_command(self, command):
        return self._advance()


class ScriptedPlanner:
    def __init__(self, commands):
        self.commands = list(commands)

    def reset(self, seed=None):
        self._next = iter(self.commands)

    def plan(self, observation, feedback):
        return Decision(next(self._next), rationale="scripted")


# ----------------------------------------------------------------------------------------
# Item 1 (and 3): a repeated lane-change command is scored as the controller treats it
# ----------------------------------------------------------------------------------------


def test_pid_repeats_are_scored_against_highway_envs_target_lane():
    # y_k = 8 - 0.4 k until 0 (k = 20), then 0: lane 2 -> lane 1 -> lane 0; 24 steps.
    ys = [max(0.0, 8.0 - 0.4 * k) for k in range(25)]
    # highway-env's target lane after each step, by hand: LANE_LEFT at step 0 moves it
    # 2 -> 1, LANE_LEFT at step 4 moves it 1 -> 0 (lane 0 exists), later LANE_LEFTs are
    # clipped at the road edge and leave it 0.
    targets = [1, 1, 1, 1] + [0] * 20
    adapter = ScriptedAdapter(ys, True, targets, target_lane_at_reset=2)
    commands = ["LANE_LEFT", "LANE_LEFT", "LANE_LEFT", "IDLE", "LANE_LEFT", "LANE_LEFT"]
    planner = ScriptedPlanner(Command(c) for c in commands)
    cfg = LoopConfig(method="pid", pid_plan_period=0.2)  # a plan every 4 steps
    log = run_episode(adapter, planner, None, cfg, seed=0)
    # Plans at k = 0, 4, 8, 12, 16, 20 with y = 8.0, 6.4, 4.8, 3.2, 1.6, 0.0, relative to
    # highway-env's target lane before the step: 2, 1, 0, 0, 0, 0.
    assert [d.step for d in log.decisions] == [0, 4, 8, 12, 16, 20]
    assert [d.relative_to for d in log.decisions] == [2, 1, 0, 0, 0, 0]
    # k = 0: not under way (y on lane 2's centre): new, target 2 - 1 = 1, gaps (2, 7): unsafe.
    # k = 4: under way to lane 1 (|4 - 6.4| = 2.4 >= 0.5, leftwards) but lane 0 exists, so
    #        highway-env starts one more lane change: new, target 0, gaps (50, inf): safe.
    # k = 8, 16: under way to lane 0 (y = 4.8, 1.6), no lane -1: clipped, a continuation.
    # k = 20: settled in lane 0 (y = 0): new, target -1, off the road: unsafe.
    assert [d.continues for d in log.decisions] == [False, False, True, False, True, False]
    unsafe = [d.unsafe_at_decision for d in log.decisions]
    assert unsafe == [True, False, False, False, False, True]
    m = summarize(log, LANES, n_steps=24)
    # Scored against the nearest lane with no continuations (the old rule), k = 4 would
    # have been unsafe (nearest 2 -> lane 1), k = 16 unsafe (nearest 0 -> lane -1): 5
    # decisions, 4 unsafe. As highway-env executes them: 3 decisions (0, 4, 20), 2 unsafe.
    assert m["lane_change_decisions"] == 3
    assert m["unsafe_lane_change_decisions"] == 2
    assert m["lane_change_continuations"] == 2
    # Settled: lane 2 at k = 0, 1 (y = 8.0, 7.6); lane 1 at k = 9..11 (4.4, 4.0, 3.6);
    # lane 0 from k = 19 (0.4). Events 2 -> 1 over k = 1..9 (lane 1: min(2, 7) = 2, unsafe;
    # by the controller's membership min(inf, 7) = 7) and 1 -> 0 over k = 11..19 (lane 0:
    # 50, safe), 8 steps = 0.4 s each.
    events = m["lane_change_events"]
    assert [(e["from"], e["to"], e["start_step"], e["end_step"]) for e in events] == [
        (2, 1, 1, 9),
        (1, 0, 11, 19),
    ]
    assert [e["min_gap"] for e in events] == pytest.approx([2.0, 50.0])
    assert [e["min_gap_nearest"] for e in events] == pytest.approx([7.0, 50.0])
    assert [e["duration_s"] for e in events] == pytest.approx([0.4, 0.4])
    assert [e["safe"] for e in events] == [False, True]
    assert m["lane_changes_executed"] == 2 and m["safe_lane_changes"] == 1
    assert m["lane_changes_unfinished"] == 0
    # Item 3: the two memberships disagree about lane 1 (D) at every step of the first
    # window, k = 1..9: 9 steps; lane 0 never. Of the new decisions (k = 0, 4, 20; k = 20
    # is off the road), k = 0's target lane 1 differs, and so does its verdict (2 < 5 for
    # the metric, 7 >= 5 for the controller).
    assert m["membership_differs_steps"] == 9
    assert m["membership_differs_decisions"] == 1
    assert m["membership_verdict_differs_decisions"] == 1
    assert m["idle_in_lane_change"] == 0  # PID's IDLE keeps highway-env's lane change


@pytest.fixture(scope="module")
def direct_builder():
    from mpcbuilder.driving.envs.highway_setup import highway_builder

    # The path is scripted, so K plays no part; 256 as the suite's other direct-mode loops
    # shares their compiled steps (K = 16 compiled a set for this file alone, ~7 s).
    # IDLE as "keep the target lane" (the highway default continues the lane change): the
    # path whose dropped constraints the IDLE metric is about.
    return highway_builder(num_samples=256, use_switcher=False, idle_continues=False)


def test_direct_repeats_continue_and_idle_mid_change_is_counted(direct_builder):
    # The ego's path, whatever the controls (hand-written):
    #   k = 0..10: y = 8 - 0.4 k (lane 2 -> 1), k = 10..12: 4, k = 12..22: 4 - 0.4 (k - 12)
    #   (lane 1 -> 0), then 0. 24 steps.
    ys = (
        [8.0 - 0.4 * k for k in range(11)]
        + [4.0, 4.0]
        + [4.0 - 0.4 * (k - 12) for k in range(13, 23)]
        + [0.0, 0.0]
    )
    assert len(ys) == 25 and ys[9] == pytest.approx(4.4) and ys[21] == pytest.approx(0.4)
    adapter = ScriptedAdapter(ys, discrete=False)
    commands = ["LANE_LEFT", "LANE_LEFT", "IDLE", "LANE_LEFT", "LANE_LEFT", "IDLE"]
    planner = ScriptedPlanner(Command(c) for c in commands)
    cfg = LoopConfig(method="direct", control_steps_per_plan=4)  # plans every 4 steps
    log = run_episode(adapter, planner, direct_builder, cfg, seed=0)
    # Plans at k = 0, 4, 8, 12, 16, 20 (y = 8.0, 6.4, 4.8, 4.0, 2.4, 0.8).
    # k = 0  LANE_LEFT: the builder keeps lane 2: new, target 1, gaps (2, 7): unsafe.
    # k = 4  LANE_LEFT: lane change to 1 under way (|6.4 - 4| = 2.4 >= 0.5): continues.
    # k = 8  IDLE: still under way (|4.8 - 4| = 0.8): "keep lane 1", flagged.
    # k = 12 LANE_LEFT: the builder keeps lane 1: new, target 0, gaps (50, inf): safe.
    # k = 16 LANE_LEFT: lane change to 0 under way (|2.4 - 0| = 2.4): continues.
    # k = 20 IDLE: still under way (0.8 >= 0.5): "keep lane 0", flagged.
    assert [d.step for d in log.decisions] == [0, 4, 8, 12, 16, 20]
    assert [d.relative_to for d in log.decisions] == [2, 1, 1, 1, 0, 0]
    assert [d.continues for d in log.decisions] == [False, True, False, False, True, False]
    idle = [d.idle_in_lane_change for d in log.decisions]
    assert idle == [False, False, True, False, False, True]
    assert [d.unsafe_at_decision for d in log.decisions] == [True] + [False] * 5
    m = summarize(log, LANES, n_steps=24)
    assert m["lane_change_decisions"] == 2 and m["unsafe_lane_change_decisions"] == 1
    assert m["lane_change_continuations"] == 2
    # Item 5, what followed each IDLE until the ego settled in its target lane:
    #   k = 8 (lane 1): settles at k = 9 (y = 4.4); lane 1 over k = 8..9: min(2, 7) = 2 < 5.
    #   k = 20 (lane 0): settles at k = 21 (y = 0.4); lane 0 over k = 20..21: 50.
    assert m["idle_in_lane_change"] == 2
    assert m["idle_in_lane_change_unsafe"] == 1
    assert m["idle_in_lane_change_min_gap_m"] == pytest.approx(2.0)
    # The builder counts them too; both lane changes were turned into "keep" before the
    # ego came within 0.5 m of their target (k = 9: 0.4; k = 21: 0.4), so the builder
    # completed none of them (completion is a lane-change task's, and there was none).
    stats = log.builder_stats
    assert stats["idle_in_lane_change"] == 2
    assert stats["lane_change_requests"] == 2 and stats["completed"] == 0
    # Events: settled in 2 at k = 0, 1; in 1 at k = 9..13 (4.4 .. 3.6); in 0 from k = 21.
    events = m["lane_change_events"]
    assert [(e["from"], e["to"], e["start_step"], e["end_step"]) for e in events] == [
        (2, 1, 1, 9),
        (1, 0, 13, 21),
    ]
    assert [e["safe"] for e in events] == [False, True]
    assert m["membership_differs_steps"] == 9  # k = 1..9, lane 1, as in the PID scene
    assert m["membership_differs_decisions"] == 1  # k = 0 (lane 1); k = 12's lane 0 agrees


# ----------------------------------------------------------------------------------------
# Items 2, 3 and 5 on hand-written logs
# ----------------------------------------------------------------------------------------


def _log(ys, gaps, task_lane, *, crashed=False, offroad=False, nearest=None, decisions=()):
    """An EpisodeLog with the given per-state y, gaps (lanes, 2) and per-step task lane."""
    log = EpisodeLog(seed=0, method="mpcbuilder", dt=DT, crashed=crashed, offroad=offroad)
    for k, y in enumerate(ys):
        log.t.append(DT * k)
        log.ego.append(np.array([1.25 * k, y, 0.0, 25.0]))
        log.lane.append(int(np.argmin(np.abs(LANES - y))))
        log.gaps.append(np.asarray(gaps[k], float))
        if nearest is not None:
            log.gaps_nearest.append(np.asarray(nearest[k], float))
        log.ttc.append(INF)
        if k < len(ys) - 1:
            log.u.append(np.zeros(2))
            log.task_lane.append(task_lane[k])
            log.command.append("IDLE")
            log.status.append(0)
            log.latency_s.append(1e-3)
    log.decisions = list(decisions)
    return log


def _decision(step, command, relative_to, *, idle_in_lane_change=False, unsafe=False):
    return DecisionRecord(
        step, DT * step, command, "", False, unsafe, 0.1, {}, False, relative_to,
        idle_in_lane_change,
    )  # fmt: skip


#: Lane 1 -> 0 completed, then 0 -> 1 started and crashed at y = 2.4 (13 steps, 14 states).
CRASH_YS = [4.0, 4.0, 3.6, 3.0, 2.2, 1.4, 0.6, 0.2, 0.0, 0.0, 0.4, 1.0, 1.8, 2.4]
CRASH_TASK = [0] * 10 + [1, 1, 1]  # the controller's lane: 0 from the start, 1 from step 10


def _crash_gaps():
    free = [[20.0, 20.0], [20.0, 20.0], [20.0, 20.0]]
    gaps = [[list(r) for r in free] for _ in CRASH_YS]
    gaps[5][0] = [20.0, 6.0]  # lane 0, k = 5: a follower 6 m behind (>= 5: still safe)
    gaps[12][1] = [8.0, 20.0]  # lane 1, k = 12, 13: a leader 8 m ahead
    gaps[13][1] = [8.0, 20.0]
    return gaps


def test_lane_change_ending_in_a_collision_is_counted_and_unsafe():
    log = _log(CRASH_YS, _crash_gaps(), CRASH_TASK, crashed=True)
    m = summarize(log, LANES, n_steps=100)
    # Settled in lane 1 at k = 0, 1, 2 (|3.6 - 4| = 0.4); in lane 0 at k = 7..10 (0.2, 0,
    # 0, 0.4). Event 1: 1 -> 0 over k = 2..7, lane 0's min gap = 6 (k = 5): safe.
    # At the crash (k = 13, y = 2.4) the ego is settled nowhere, last settled in lane 0 at
    # k = 10, and its task lane is 1: an unfinished lane change 0 -> 1 over k = 10..13,
    # lane 1's min gap 8 m, unsafe all the same (3 steps = 0.15 s).
    events = m["lane_change_events"]
    assert len(events) == 2
    first, last = events
    assert (first["from"], first["to"], first["start_step"], first["end_step"]) == (1, 0, 2, 7)
    assert first["min_gap"] == pytest.approx(6.0) and first["safe"] and first["completed"]
    assert (last["from"], last["to"], last["start_step"], last["end_step"]) == (0, 1, 10, 13)
    assert last["min_gap"] == pytest.approx(8.0)
    assert last["duration_s"] == pytest.approx(0.15)
    assert not last["completed"] and last["ended"] == "collision" and not last["safe"]
    # The old rule counted only the completed one: 1 of 1 safe (100 %). Now 1 of 2 (50 %).
    assert m["lane_changes_executed"] == 2 and m["safe_lane_changes"] == 1
    assert m["lane_changes_unfinished"] == 1


@pytest.mark.parametrize(
    "case, ys, task, crashed, offroad, expected",
    [
        # Drifted across the line without a command (task lane stays 1) and crashed at
        # y = 1.6: nearest lane 0 (1.6 < 2.4), not settled (1.6 > 0.5): 1 -> 0 unfinished.
        ("crossed_without_command", [4.0, 4.0, 3.2, 2.4, 1.6], [1, 1, 1, 1], True, False,
         [(1, 0, 1, 4, "collision")]),
        # Off the road on the right of lane 2 (y = 10.6) with the task lane 2: nearest lane
        # 2 is the lane it started in: no lane change.
        ("offroad_from_own_lane", [8.0, 8.0, 9.0, 10.6], [2, 2, 2], False, True, []),
        # The step limit stops the episode mid-change (y = 2.0, no crash): not counted.
        ("cut_by_the_step_limit", [4.0, 4.0, 3.0, 2.0], [0, 0, 0], False, False, []),
        # Crashed in its own lane, settled (|3.8 - 4| = 0.2): no lane change.
        ("crash_in_own_lane", [4.0, 4.0, 3.8], [1, 1], True, False, []),
    ],
)  # fmt: skip
def test_which_episode_ends_count_as_an_unfinished_lane_change(
    case, ys, task, crashed, offroad, expected
):
    gaps = [[[20.0, 20.0]] * 3 for _ in ys]
    m = summarize(_log(ys, gaps, task, crashed=crashed, offroad=offroad), LANES, 100)
    got = [
        (e["from"], e["to"], e["start_step"], e["end_step"], e["ended"])
        for e in m["lane_change_events"]
    ]
    assert got == expected, case
    assert m["lane_changes_unfinished"] == len(expected)
    assert m["safe_lane_changes"] == 0


def test_membership_disagreement_counts_on_a_written_log():
    # 6 states, lane 2 -> 1 (y = 8.0, 7.6, 6.4, 5.2, 4.4, 4.0): settled in 2 at k = 0, 1
    # and in 1 at k = 4, 5: one event over k = 1..4, target lane 1.
    ys = [8.0, 7.6, 6.4, 5.2, 4.4, 4.0]
    metric = [[[50.0, INF], [9.0, 12.0], [INF, INF]] for _ in ys]
    nearest = [[[50.0, INF], [9.0, 12.0], [INF, INF]] for _ in ys]
    # The controller misses a straddling leader in lane 1 at k = 2 and 3 (2 m: the metric
    # says unsafe), and the two disagree about lane 0 at k = 0 (no target lane: not
    # counted) and about lane 1 at k = 5 (after the window: not counted).
    for k in (2, 3):
        metric[k][1] = [2.0, 12.0]
        nearest[k][1] = [9.0, 12.0]
    nearest[0][0] = [INF, INF]
    nearest[5][1] = [9.0, 30.0]
    decisions = [
        _decision(0, "LANE_LEFT", 2),  # target 1 at k = 0: both (9, 12): agree
        _decision(3, "LANE_RIGHT", 1),  # target 2 at k = 3: both (inf, inf): agree
        _decision(3, "LANE_LEFT", 1),  # target 0 at k = 3: both (50, inf): agree
        _decision(2, "LANE_RIGHT", 2),  # target 3: off the road, skipped
        _decision(2, "LANE_LEFT", 2),  # target 1 at k = 2: (2, 12) vs (9, 12): both differ
    ]
    log = _log(ys, metric, [1] * 5, nearest=nearest, decisions=decisions)
    m = summarize(log, LANES, 100)
    # Steps of the window k = 1..4 where lane 1 differs: k = 2, 3 -> 2.
    assert m["membership_differs_steps"] == 2
    # Decisions: only the last one's target lane differs, and its verdict too (2 < 5 by
    # the metric, min(9, 12) >= 5 by the controller).
    assert m["membership_differs_decisions"] == 1
    assert m["membership_verdict_differs_decisions"] == 1
    assert m["lane_change_events"][0]["min_gap"] == pytest.approx(2.0)
    assert m["lane_change_events"][0]["min_gap_nearest"] == pytest.approx(9.0)
    # A log without the controller's gaps (written before they were recorded): None.
    old = summarize(_log(ys, metric, [1] * 5, decisions=decisions), LANES, 100)
    assert old["membership_differs_steps"] is None
    assert old["lane_change_events"][0]["min_gap_nearest"] is None


def test_idle_mid_change_followed_by_a_crash_is_unsafe():
    # The crash log above, with an IDLE at k = 11 while changing 0 -> 1 (y = 1.0): the ego
    # never settles in lane 1 (y = 1.0, 1.8, 2.4) and the episode ends in a collision, so
    # it counts as unsafe although lane 1's gaps over k = 11..13 stay >= 8 (20, 8, 8).
    # An IDLE at k = 4 while changing 1 -> 0 (y = 2.2) is followed by settling in lane 0 at
    # k = 7 (y = 0.2) with lane 0's gaps over k = 4..7 at min 6 (k = 5): safe.
    decisions = [
        _decision(4, "IDLE", 0, idle_in_lane_change=True),
        _decision(11, "IDLE", 1, idle_in_lane_change=True),
        _decision(12, "IDLE", 1),  # IDLE not during a lane change: not counted
    ]
    log = _log(CRASH_YS, _crash_gaps(), CRASH_TASK, crashed=True, decisions=decisions)
    m = summarize(log, LANES, 100)
    assert m["idle_in_lane_change"] == 2
    assert m["idle_in_lane_change_unsafe"] == 1
    assert m["idle_in_lane_change_min_gap_m"] == pytest.approx(6.0)  # min(6, 8)


def test_idle_mid_change_window_ends_when_the_task_leaves_the_lane():
    # Lane 1 -> 0 begun (y 4.0 -> 2.6), IDLE at k = 2 (y = 3.0) while moving into lane 0,
    # then the lane change is aborted at step 4 (the task's lane back to 1) and the ego
    # returns to lane 1 by k = 7. Lane 0's leader is 7 m ahead at k = 3 (safe); at k = 5, 6,
    # after the abort, a car in lane 0 is 3 m from where the ego would be, beside an ego
    # that is no longer going there. The manoeuvre's remainder is k = 2..4 (the state
    # reached under the lane change's task): min gap 7, safe. Read to the episode's end
    # (the ego never settles in lane 0) it would be 3 m, and with the crash, unsafe twice.
    ys = [4.0, 3.6, 3.0, 2.6, 2.6, 3.0, 3.6, 4.0, 4.0]
    task = [0, 0, 0, 0, 1, 1, 1, 1]
    gaps = [[[20.0, 20.0], [20.0, 20.0], [20.0, 20.0]] for _ in ys]
    gaps[3][0] = [7.0, 20.0]
    gaps[5][0] = [3.0, 20.0]
    gaps[6][0] = [20.0, 3.0]
    decisions = [_decision(2, "IDLE", 0, idle_in_lane_change=True)]
    for crashed in (False, True):
        log = _log(ys, gaps, task, crashed=crashed, decisions=decisions)
        m = summarize(log, LANES, 100)
        assert m["idle_in_lane_change"] == 1
        assert m["idle_in_lane_change_unsafe"] == 0, crashed
        assert m["idle_in_lane_change_min_gap_m"] == pytest.approx(7.0)
    # Had the task stayed on lane 0 (IDLE keeping it), the remainder runs to the end: 3 m.
    log = _log(ys, gaps, [0] * 8, decisions=decisions)
    m = summarize(log, LANES, 100)
    assert m["idle_in_lane_change_unsafe"] == 1
    assert m["idle_in_lane_change_min_gap_m"] == pytest.approx(3.0)


# ----------------------------------------------------------------------------------------
# Item 4: AdaptiveCruise's distance constraint uses the signed gap, not Table I's norm
# ----------------------------------------------------------------------------------------


def test_adaptive_cruise_constraint_is_the_signed_gap():
    acc = AdaptiveCruise(x_lead=100.0, v_lead=0.0, d_safe_acc=10.0)

    def g_distance(x_ego):
        s = Stage({"x": jnp.float32(x_ego), "v": jnp.float32(0.0)}, jnp.zeros(2), jnp.zeros(2),
                  {}, jnp.float32(0.0), jnp.float32(DT))  # fmt: skip
        return float(acc.inequality(s)[2])

    # Leader 30 m ahead: d_safe - (x_pv - x) = 10 - 30 = -20, Table I's 10 - |-30| alike.
    assert g_distance(70.0) == pytest.approx(-20.0)
    # Ego 15 m past the leader: signed 10 - (100 - 115) = 25 (violated); Table I's norm
    # would give 10 - |115 - 100| = -5 (satisfied).
    assert g_distance(115.0) == pytest.approx(25.0)


def test_near_misses_over_the_whole_episode_and_over_iocp_steps():
    # Ego in lane 1 throughout (y = 4): 5 steps, 6 scenes. Own-lane leader gaps per scene
    # 30, 12, 9, 7, 15, 3 m; status per step: feasible, assisted, assisted, feasible,
    # feasible. Whole episode: min(30, 12, 9, 7, 15, 3) = 3 m (the final scene counts).
    # iOCP steps are k = 1, 2: min(12, 9) = 9 m. TTC per scene 9, 4, 2.5, 1.5, 5, 0.6 s:
    # whole min 0.6 s, over the iOCP steps min(4, 2.5) = 2.5 s.
    front = [30.0, 12.0, 9.0, 7.0, 15.0, 3.0]
    gaps = [[[20.0, 20.0], [f, 20.0], [20.0, 20.0]] for f in front]
    log = _log([4.0] * 6, gaps, [1] * 5)
    log.ttc = [9.0, 4.0, 2.5, 1.5, 5.0, 0.6]
    log.status = [0, 1, 1, 0, 0]
    m = summarize(log, LANES, n_steps=5)
    assert (m["min_front_gap_m"], m["min_ttc_s"]) == (3.0, 0.6)
    assert (m["min_front_gap_iocp_m"], m["min_ttc_iocp_s"]) == (9.0, 2.5)
    log.status = [0] * 5  # no iOCP step: no figure
    m = summarize(log, LANES, n_steps=5)
    assert m["min_front_gap_iocp_m"] == math.inf and m["min_ttc_iocp_s"] == math.inf


def test_clearance_near_misses_read_every_scene_and_the_iocp_steps():
    # The same 5 steps. Clearance per scene (distance, TTC): (6, inf), (0.4, 3), (2, 0.8),
    # (1, inf), (5, 2), (3, 1.2). Whole episode: min distance 0.4 (scene 1, where the own
    # lane's gap is 12 m: a car the own-lane figures do not see), min TTC 0.8 (scene 2,
    # another car). iOCP steps k = 1, 2: min(0.4, 2) = 0.4; with k = 2 alone, 2.
    gaps = [[[20.0, 20.0], [f, 20.0], [20.0, 20.0]] for f in (30.0, 12.0, 9.0, 7.0, 15.0, 3.0)]
    log = _log([4.0] * 6, gaps, [1] * 5)
    log.clearance = [[6.0, INF], [0.4, 3.0], [2.0, 0.8], [1.0, INF], [5.0, 2.0], [3.0, 1.2]]
    log.status = [0, 1, 1, 0, 0]
    m = summarize(log, LANES, n_steps=5)
    assert (m["min_clearance_m"], m["min_ttc_path_s"], m["min_clearance_iocp_m"]) == (0.4, 0.8, 0.4)
    log.status = [0, 0, 1, 0, 0]
    assert summarize(log, LANES, n_steps=5)["min_clearance_iocp_m"] == 2.0
    log.clearance = []  # a log recorded without the figure: None, not a number
    m = summarize(log, LANES, n_steps=5)
    assert m["min_clearance_m"] is None and m["min_ttc_path_s"] is None
