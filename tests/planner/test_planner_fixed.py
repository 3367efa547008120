"""planner.FixedPlanner: the same command at every plan, and a Planner."""

from __future__ import annotations

import pytest

from mpcbuilder.driving import Command
from planner import Decision, FixedPlanner, Planner


def test_the_same_decision_at_every_plan_whatever_it_is_shown():
    p = FixedPlanner(Command.LANE_LEFT, rationale="scripted")
    assert isinstance(p, Planner)
    p.reset(7)
    answers = [p.plan(obs, None) for obs in (None, object(), "scene")]
    assert answers == [Decision(Command.LANE_LEFT, rationale="scripted")] * 3
    assert not answers[0].fallback


def test_a_command_that_is_not_a_command_is_refused():
    with pytest.raises(TypeError, match="must be a Command"):
        FixedPlanner("IDLE")  # a string, not Command.IDLE
