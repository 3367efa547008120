"""``abort_only_for_target_lane``: a lane change that fails its check only on what keeping
the origin lane shares (a leader braking ahead in that lane) goes on; one that fails on
the target lane is aborted as before. By hand on the host, and the same verdict in the
graph."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpcbuilder.driving import Command, MPCBuilder, SwitchStatus, Task
from mpcbuilder.driving.closed_loop import controller
from mpcbuilder.driving.closed_loop.control import solve
from mpcbuilder.driving.closed_loop.tasks import STAT_NAMES, TaskCode, advance, initial_tasks
from mpcbuilder.driving.envs.highway_setup import highway_builder
from tests.scene_sim import SceneSim, perceived

K = 256
EGO = [0.0, 4.0, 0.0, 25.0]
#: relative to the ego: a leader in its own lane 14 m ahead at 18 m/s (the ACC's d_safe,
#: 10 m + 7^2 / 8 m, is violated at once), and a car alongside in the target lane 0
LEADER, ALONGSIDE = [14.0, 4.0, 18.0, 0.0], [2.0, 0.0, 25.0, 0.0]
#: a car far ahead in lane 2, out of every primitive's reach: both scenes of the graph
#: test have two rows, so that they share one compilation
FAR = [150.0, 8.0, 25.0, 0.0]
#: one jitted step for every test (the controller is an argument: a cache hit per structure)
SOLVE = jax.jit(solve)


def test_the_option_needs_the_rule_it_changes():
    with pytest.raises(ValueError, match="abort_only_for_target_lane .* lesser_evil=True"):
        MPCBuilder(abort_only_for_target_lane=True)
    with pytest.raises(ValueError, match="use_switcher=True"):
        highway_builder(num_samples=K, use_switcher=False, abort_only_for_target_lane=True)


def _under_way(option: bool, cars) -> tuple[MPCBuilder, SceneSim]:
    """A lane change from lane 1 to lane 0 taken on a free road, then ``cars`` appear
    (relative to the ego): the step that follows runs the abort test."""
    sim = SceneSim(EGO, [[60.0, 4.0, 25.0, 0.0]])
    builder = highway_builder(
        num_samples=K, abort_solves_keep=True, abort_only_for_target_lane=option
    )
    builder.reset(sim.obs(), key=5)
    u, rep = builder.step(sim.obs(), Command.LANE_LEFT)
    assert rep.status is SwitchStatus.FEASIBLE and builder.task == Task(Command.LANE_LEFT, 0, 1)
    sim.step(u)
    sim.vehicles = np.array([np.add(c, [sim.ego[0], 0.0, 0.0, 0.0]) for c in cars])
    return builder, sim


@pytest.mark.parametrize("option", [False, True])
def test_a_leader_braking_ahead_is_no_reason_to_abort(option):
    builder, sim = _under_way(option, [LEADER])
    _, rep = builder.step(sim.obs())
    check = rep.abort_check
    assert rep.violation.constraint == "adaptive_cruise/d_safe" and check is not None
    # the plan solved for keeping lane 1 fails by less (it brakes only), so without the
    # option the builder goes back behind the leader; with it, the lane change goes on
    assert 0 < check.keep_excess < check.lane_change_excess
    assert check.lateral_feasible is (True if option else None)
    assert check.aborted is (not option)
    want = Task.keep(1) if not option else Task(Command.LANE_LEFT, 0, 1)
    assert builder.task == want
    assert (builder.stats.aborted, builder.stats.abort_declined) == (
        (1, 0) if not option else (0, 1)
    )


def test_a_car_alongside_in_the_target_lane_still_aborts():
    builder, sim = _under_way(True, [LEADER, ALONGSIDE])
    _, rep = builder.step(sim.obs())
    check = rep.abort_check
    assert check.lateral_feasible is False and check.aborted
    assert builder.task == Task.keep(1) and builder.stats.aborted == 1


def _graph_step(builder: MPCBuilder, obs, state):
    ctrl = controller(builder)
    p = perceived(obs)
    change = TaskCode(jnp.int32(1), jnp.int32(0), jnp.int32(1))
    tasks = initial_tasks(jnp.int32(1))._replace(task=change, target=change)
    _, outcome, _ = SOLVE(ctrl, p, tasks, state)
    new, _ = advance(
        tasks, outcome, p.ego[1], jnp.int32(1), p.lane_centers, use_switcher=True, lesser_evil=True
    )
    return outcome, dict(zip(STAT_NAMES, np.asarray(new.stats).tolist(), strict=True))


@pytest.mark.parametrize("cars, lateral_ok", [([LEADER, FAR], True), ([LEADER, ALONGSIDE], False)])
def test_the_graph_takes_the_host_s_decision(cars, lateral_ok):
    builder, sim = _under_way(True, cars)
    state = jax.tree.map(jnp.asarray, builder.solver_state)
    obs = sim.obs()
    _, rep = builder.step(obs)
    outcome, stats = _graph_step(builder, obs, state)
    assert bool(outcome.lateral_feasible) is rep.abort_check.lateral_feasible is lateral_ok
    host = builder.stats
    assert (stats["aborted"], stats["abort_declined"]) == (host.aborted, host.abort_declined)
    assert host.aborted + host.abort_declined == 1


def test_without_the_option_the_graph_reads_no_target_lane_check():
    builder, sim = _under_way(False, [LEADER])
    state = jax.tree.map(jnp.asarray, builder.solver_state)
    outcome, stats = _graph_step(builder, sim.obs(), state)
    assert not bool(outcome.lateral_feasible) and stats["aborted"] == 1


def test_the_target_lane_abort_condition_reaches_lvlm_mpcbuilder_only():
    from benchmarks import paper_table
    from benchmarks.experiment.conditions import CONDITIONS, episode_specs
    from benchmarks.experiment.factories import make_builder

    main = episode_specs([CONDITIONS["main"]], [100])[0]
    assert "abort_only_for_target_lane" not in main.builder  # old rows keep their keys
    assert not make_builder(main).abort_only_for_target_lane
    (spec,) = episode_specs([CONDITIONS["target_lane_abort"]], [100])  # no direct method
    assert spec.method == "mpcbuilder" and spec.builder["abort_only_for_target_lane"] is True
    b = make_builder(spec)
    assert b.abort_only_for_target_lane and b.abort_solves_keep
    assert b.assigner.predict_leader_braking and b.assigner.engage_at_safe_distance
    args = paper_table.parse_args(["--target-lane-abort"])
    assert [c.name for c in paper_table.conditions_for(args)] == ["main", "target_lane_abort"]
