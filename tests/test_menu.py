"""MPC Builder's feasibility menu: every command checked before a decision, in one call."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mpcbuilder.driving.commands import MPC_COMMANDS, Command
from mpcbuilder.driving.envs.highway_setup import highway_builder
from mpcbuilder.driving.menu import Verdict
from mpcbuilder.driving.scene import Observation
from planner.prompt import PromptBuilder

LANES = (0.0, 4.0, 8.0)


def _scene(y: float, vehicles) -> Observation:
    return Observation(0.0, [0.0, y, 0.0, 25.0], np.asarray(vehicles, float).reshape(-1, 4), LANES)


@pytest.fixture(scope="module")
def builder():
    return highway_builder(num_samples=64)


def test_verdicts_name_the_reason(builder):
    # Lane 1; a car alongside in lane 0 (2 m ahead), lane 2 free; nothing ahead.
    obs = _scene(4.0, [[2.0, 0.0, 25.0, 0.0]])
    builder.reset(obs)
    menu = {e.command: e for e in builder.feasibility_menu(obs)}
    assert list(menu) == list(MPC_COMMANDS)
    left = menu[Command.LANE_LEFT]
    assert left.verdict is Verdict.INFEASIBLE
    assert left.violation.primitive == "lane_change" and left.violation.step == 0
    assert "lane_change/gap" in left.describe()
    assert menu[Command.IDLE].verdict is Verdict.FEASIBLE
    assert menu[Command.LANE_RIGHT].verdict is Verdict.FEASIBLE
    # Nothing changed: the builder still keeps lane 1, with no switch pending.
    assert builder.task == builder.target and builder.task.lane == 1


def test_refused_and_continuing_commands(builder):
    obs = _scene(0.0, [])
    builder.reset(obs)
    menu = {e.command: e for e in builder.feasibility_menu(obs)}
    assert menu[Command.LANE_LEFT].verdict is Verdict.REFUSED
    assert "no lane to the left" in menu[Command.LANE_LEFT].describe()
    builder.request(Command.LANE_RIGHT, obs)
    builder.step(obs)
    moving = dataclasses.replace(obs, ego=np.array([1.0, 1.0, 0.0, 25.0]))
    menu = {e.command: e for e in builder.feasibility_menu(moving)}
    assert menu[Command.LANE_RIGHT].verdict is Verdict.CONTINUES
    # the highway default: IDLE continues the lane change too
    assert menu[Command.IDLE].verdict is Verdict.CONTINUES


def test_idle_mid_manoeuvre_continues_only_with_idle_continues(builder):
    obs = _scene(0.0, [])
    moving = dataclasses.replace(obs, ego=np.array([1.0, 1.0, 0.0, 25.0]))  # 1 m across
    for idle_continues, after in ((False, "IDLE"), (True, "LANE_RIGHT")):
        b = highway_builder(num_samples=64, idle_continues=idle_continues)
        b.reset(obs)
        b.request(Command.LANE_RIGHT, obs)
        b.step(obs)
        assert b.task.command is Command.LANE_RIGHT and b.lane_change_in_progress(moving)
        menu = {e.command: e for e in b.feasibility_menu(moving)}
        assert (menu[Command.IDLE].verdict is Verdict.CONTINUES) is idle_continues
        b.request(Command.IDLE, moving)
        # the target: the lane change itself (its gap constraints), or keeping lane 1
        assert b.target.command.name == after and b.target.lane == 1
        assert b.stats.idle_in_lane_change == 1


def test_one_compilation_per_tuple_of_structures(builder):
    from mpcbuilder.driving.menu import _MENU_CHECK

    obs = _scene(4.0, [[30.0, 4.0, 20.0, 0.0]])
    builder.reset(obs)
    builder.feasibility_menu(obs)
    before = _MENU_CHECK.compilations
    for dx in (25.0, 35.0, 45.0):  # other numbers, the same structures (ACC behind a leader)
        builder.feasibility_menu(_scene(4.0, [[dx, 4.0, 21.0, 0.0]]))
    assert _MENU_CHECK.compilations == before


def test_the_prompt_lists_the_menu_for_the_planners_commands(builder):
    obs = _scene(4.0, [[2.0, 0.0, 25.0, 0.0]])
    builder.reset(obs)
    menu = builder.feasibility_menu(obs)
    prompt = PromptBuilder(vision=False, commands=(Command.IDLE, Command.LANE_LEFT))
    user = prompt.build(obs, None, (), menu)[1]["content"]
    assert "MPC Builder checked every command" in user
    assert "- LANE_LEFT: infeasible (inequality constraint lane_change/gap" in user
    assert "- IDLE: feasible" in user and "LANE_RIGHT" not in user.split("checked")[1]
    assert user.index("MPC Builder checked") < user.index("Sensor observation")
    # Without a menu the prompt is what it was (recordings keep their keys).
    assert "checked every command" not in prompt.build(obs)[1]["content"]


def test_the_loop_refuses_a_menu_it_cannot_deliver(builder):
    pytest.importorskip("highway_env")
    from mpcbuilder.driving.envs import HighwayAdapter, HighwayConfig
    from mpcbuilder.driving.envs.episode import LoopConfig, run_episode

    class NoMenu:
        def reset(self, seed=None):
            pass

        def plan(self, observation, feedback):
            raise AssertionError("never asked")

    with pytest.raises(ValueError, match="method 'mpcbuilder' only"):
        LoopConfig(method="direct", feasibility_menu=True)
    adapter = HighwayAdapter(HighwayConfig(render=False))
    with pytest.raises(TypeError, match="takes no menu"):
        run_episode(adapter, NoMenu(), builder, LoopConfig(feasibility_menu=True, max_steps=5))
    adapter.close()
