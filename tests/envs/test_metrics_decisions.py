"""Which planning steps count as lane-change decisions, on a hand-written episode log.

Six planning steps, written out below with the answer worked out by hand: a first
LANE_LEFT (a new decision, into a 3 m gap: unsafe), the same LANE_LEFT repeated while
the ego is still moving into the target lane (a continuation), a fallback that carries
LANE_LEFT as "keep the current task" (no decision), IDLE, a LANE_RIGHT into a free lane
(a new, safe decision) and a LANE_LEFT from lane 0 (a new decision towards no lane:
unsafe). So: 3 lane-change decisions, 2 unsafe, 1 continuation, 1 fallback.
"""

from __future__ import annotations

import numpy as np

from mpcbuilder.driving.envs.episode import DecisionRecord, EpisodeLog
from mpcbuilder.driving.envs.metrics import summarize

LANES = np.array([0.0, 4.0, 8.0])


def _decision(step, command, *, fallback=False, continues=False, unsafe=False):
    return DecisionRecord(
        step=step,
        time=step * 0.05,
        command=command,
        rationale="",
        fallback=fallback,
        unsafe_at_decision=unsafe,
        latency_s=1.0,
        info={"prompt_tokens": 100, "completion_tokens": 10, "cached_tokens": 60},
        continues=continues,
    )


def _log() -> EpisodeLog:
    log = EpisodeLog(seed=0, method="mpcbuilder", dt=0.05)
    ys = [8.0, 7.0, 6.0, 5.0, 4.0, 4.0, 4.0]  # lane 2 -> lane 1
    for k, y in enumerate(ys):
        log.t.append(k * 0.05)
        log.ego.append(np.array([25.0 * 0.05 * k, y, 0.0, 25.0]))
        log.lane.append(int(np.argmin(np.abs(LANES - y))))
        log.gaps.append(np.full((3, 2), 50.0))
        log.ttc.append(np.inf)
        if k < len(ys) - 1:
            log.u.append(np.zeros(2))
            log.task_lane.append(1)
            log.command.append("LANE_LEFT")
            log.status.append(0)
            log.latency_s.append(1e-3)
    log.decisions = [
        _decision(0, "LANE_LEFT", unsafe=True),
        _decision(1, "LANE_LEFT", continues=True),
        _decision(2, "LANE_LEFT", fallback=True),
        _decision(3, "IDLE"),
        _decision(4, "LANE_RIGHT"),
        _decision(5, "LANE_LEFT", unsafe=True),
    ]
    return log


def test_repeats_and_fallbacks_are_not_lane_change_decisions():
    s = summarize(_log(), LANES, n_steps=6)
    assert s["planning_steps"] == 6
    assert s["lane_change_decisions"] == 3
    assert s["unsafe_lane_change_decisions"] == 2
    assert s["lane_change_continuations"] == 1
    assert s["planner_fallbacks"] == 1
    # What the planner answered, fallbacks left out: LANE_LEFT x3, IDLE, LANE_RIGHT.
    assert s["planner_commands"] == {"IDLE": 1, "LANE_LEFT": 3, "LANE_RIGHT": 1}
    assert s["planner_prompt_tokens"] == 600 and s["planner_cached_tokens"] == 360
    assert s["lane_changes_executed"] == 1 and s["safe_lane_changes"] == 1


def test_the_rows_reckless_lane_changes_and_the_draws_behind_them():
    """The row's ``reckless_decisions`` counts new lane-change decisions that ignored a
    gap; ``gap_draws`` counts every too-small gap drawn for, in every decision (a draw
    that was not reckless ends in a wait)."""
    from benchmarks.experiment.rows import episode_outcome

    log = _log()
    draws = {0: (1, True), 1: (0, True), 2: (0, True), 3: (2, False), 4: (1, False), 5: (1, True)}
    for d in log.decisions:
        d.info["gap_draws"], d.info["ignored_gap"] = draws[d.step]
    row = episode_outcome(log, LANES, n_steps=6)
    # the continuation (step 1) and the fallback (step 2) carry the flag but decide nothing
    assert row["reckless_decisions"] == 2
    assert row["gap_draws"] == 1 + 2 + 1 + 1
