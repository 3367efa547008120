import time

import pytest
from chat_server import answer, stall

from mpcbuilder.driving.commands import Command
from planner.asynchronous import AsyncPlanner
from planner.base import Decision, Planner
from planner.client import ReplayMissError
from planner.lvlm import LVLMPlanner


def test_never_waits_and_adopts_when_the_answer_arrives(chat_server, make_client, observation):
    chat_server.script(stall(0.3, then=answer("LANE_LEFT", "go left")), answer("IDLE"))
    with AsyncPlanner(LVLMPlanner(make_client())) as planner:
        assert isinstance(planner, Planner)
        start = time.monotonic()
        first = planner.plan(observation(0.0), None)
        second = planner.plan(observation(0.1), None)
        assert time.monotonic() - start < 0.2  # the 0.3 s answer did not block the loop
        for d in (first, second):
            assert d.fallback and d.info["pending"] and d.command is Command.IDLE
        assert planner.in_flight

        assert planner.wait(timeout=2.0) and len(chat_server.requests) == 1
        adopted = planner.plan(observation(0.5), None)
        assert adopted.command is Command.LANE_LEFT and not adopted.fallback
        assert adopted.rationale == "go left" and adopted.info["asynchronous"]
        assert adopted.info["age_s"] >= 0.3 and adopted.info["age_sim_s"] == pytest.approx(0.5)
        assert planner.current_command is Command.LANE_LEFT
        assert len(chat_server.requests) == 1  # the next request waits for feedback on it

        waiting = planner.plan(observation(0.6), None)
        assert waiting.fallback and waiting.command is Command.LANE_LEFT
        assert planner.wait(timeout=2.0) and len(chat_server.requests) == 2
        stats = planner.episode_stats()
        assert stats["asynchronous"]["adopted"] == 1 and stats["asynchronous"]["pending_steps"] == 3
        assert stats["decisions"] == 2  # the inner planner's accounting


class Broken:
    def reset(self, seed=None):
        pass

    def plan(self, observation, feedback) -> Decision:
        raise RuntimeError("boom")


class Missing(Broken):
    def plan(self, observation, feedback) -> Decision:
        raise ReplayMissError("abc", "request abc is not in the recording")


def test_a_failing_planner_does_not_stop_the_loop(observation):
    with AsyncPlanner(Broken()) as planner:
        planner.plan(observation(0.0), None)
        planner.wait(1.0)
        decision = planner.plan(observation(0.1), None)
        assert (
            decision.fallback
            and decision.info["failure"] == "internal"
            and "boom" in decision.rationale
        )


def test_replay_miss_propagates(observation):
    with AsyncPlanner(Missing()) as planner:
        planner.plan(observation(0.0), None)
        planner.wait(1.0)
        with pytest.raises(ReplayMissError):
            planner.plan(observation(0.1), None)


def test_reset_drops_the_decision_in_flight(chat_server, make_client, observation):
    chat_server.script(stall(0.2, then=answer("LANE_RIGHT")))
    with AsyncPlanner(LVLMPlanner(make_client())) as planner:
        planner.plan(observation(0.0), None)
        planner.reset(seed=0)
        assert not planner.in_flight
        decision = planner.plan(observation(0.0), None)
        assert decision.info.get("pending") and decision.command is Command.IDLE
