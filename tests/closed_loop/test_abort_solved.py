"""``abort_solves_keep``: the abort test checks "keep the origin lane" with a plan solved
for it, on the host builder and in the graph (both schedules), with the same decision."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpcbuilder.driving import Command, SwitchStatus, Task
from mpcbuilder.driving.batched import Perceived
from mpcbuilder.driving.builder import MPCBuilder
from mpcbuilder.driving.closed_loop import controller
from mpcbuilder.driving.closed_loop.control import initial_solver_state, solve, solve_batch
from mpcbuilder.driving.closed_loop.tasks import STAT_NAMES, TaskCode, advance, initial_tasks
from mpcbuilder.driving.envs.highway_setup import highway_builder
from tests.scene_sim import LANES, SceneSim, perceived

K = 256
EGO = [0.0, 4.0, 0.0, 25.0]
ALONGSIDE = [2.0, 0.0, 25.0, 0.0]  # in lane 0, 2 m ahead at the ego's speed


def test_the_option_needs_the_rule_it_changes():
    with pytest.raises(ValueError, match="lesser_evil=True"):
        MPCBuilder(abort_solves_keep=True)
    with pytest.raises(ValueError, match="use_switcher=True"):
        highway_builder(num_samples=K, use_switcher=False, abort_solves_keep=True)
    assert highway_builder(num_samples=K, abort_solves_keep=True).abort_solves_keep


def _lane_change(lane: int) -> TaskCode:
    return TaskCode(jnp.int32(1 if lane == 0 else 2), jnp.int32(lane), jnp.int32(1))


def _executing_batch():
    """Four episodes in lane 1, a car alongside in lane 0 and a slow leader too close in
    lane 1 (so that keeping lane 1 is infeasible too): executing a lane change to lane 0
    and one to lane 2 (both fail their check: the abort test is read), keeping lane 1,
    and a pending switch to lane 0 (the switcher's decision, not the abort's)."""
    ctrl = controller(highway_builder(num_samples=K, abort_solves_keep=True))
    vehicles = jnp.array([ALONGSIDE, [9.0, 4.0, 20.0, 0.0]])
    p = Perceived(jnp.array(EGO), vehicles, jnp.array([True, True]), jnp.asarray(LANES))
    keep = initial_tasks(jnp.int32(1))
    batch = [
        keep._replace(task=_lane_change(0), target=_lane_change(0)),
        keep._replace(task=_lane_change(2), target=_lane_change(2)),
        keep,
        keep._replace(target=_lane_change(0)),
    ]
    stack = lambda xs: jax.tree.map(lambda *x: jnp.stack(x), *xs)  # noqa: E731
    states = stack([initial_solver_state(ctrl, jax.random.key(s)) for s in (1, 2, 3, 4)])
    return ctrl, stack([p] * 4), stack(batch), states


def test_the_keep_plan_is_solved_where_the_abort_is_read_in_both_schedules():
    ctrl, p, tasks, states = _executing_batch()
    u_sel, out_sel, _ = jax.jit(jax.vmap(lambda p, t, s: solve(ctrl, p, t, s)))(p, tasks, states)
    # the executed lane changes fail their check and read the test, whose plan for keeping
    # lane 1 fails behind the close leader; the other two keep the neutral value
    assert np.asarray(out_sel.feasible).tolist() == [False, False, False, False]
    assert np.asarray(out_sel.back_feasible).tolist() == [False, False, True, True]
    excess = np.asarray(out_sel.back_excess)
    assert (excess[:2] > 0).all() and excess[2:].tolist() == [0.0, 0.0]
    # one padded chunk of 4 (the gather's chunking is tested with the iOCP's, test_loop.py)
    u, out, _ = jax.jit(lambda p, t, s: solve_batch(ctrl, p, t, s, 4))(p, tasks, states)
    assert np.asarray(out.mode).tolist() == np.asarray(out_sel.mode).tolist()
    assert np.asarray(out.back_feasible).tolist() == np.asarray(out_sel.back_feasible).tolist()
    np.testing.assert_allclose(np.asarray(out.back_excess), np.asarray(out_sel.back_excess))
    np.testing.assert_allclose(np.asarray(u), np.asarray(u_sel), atol=1e-5)


def test_the_host_and_the_graph_take_the_same_abort_decision():
    """The host builder executes a lane change to lane 0; then a car is alongside in lane
    0. Given the host's solver state and the new observation, the in-graph step decides
    the abort as the host did, with the same check of keeping lane 1."""
    sim = SceneSim(EGO, [[60.0, 4.0, 25.0, 0.0]])
    builder = highway_builder(num_samples=K, abort_solves_keep=True)
    builder.reset(sim.obs(), key=5)
    u, rep = builder.step(sim.obs(), Command.LANE_LEFT)
    assert rep.status is SwitchStatus.FEASIBLE and builder.task == Task(Command.LANE_LEFT, 0, 1)
    assert rep.abort_check is None  # a feasible step runs no abort test
    sim.step(u)
    state = jax.tree.map(jnp.asarray, builder.solver_state)
    sim.vehicles = np.vstack([np.array(ALONGSIDE) + [sim.ego[0], 0, 0, 0], sim.vehicles])
    obs = sim.obs()
    u_host, rep = builder.step(obs)
    assert obs.ego_lane == 1 and rep.violation is not None  # the abort test was read

    ctrl = controller(builder)
    p = perceived(obs)
    tasks = initial_tasks(jnp.int32(1))._replace(task=_lane_change(0), target=_lane_change(0))
    u_graph, outcome, _ = jax.jit(lambda p, t, s: solve(ctrl, p, t, s))(p, tasks, state)
    new, _ = advance(
        tasks, outcome, p.ego[1], jnp.int32(1), p.lane_centers, use_switcher=True, lesser_evil=True
    )
    stats = dict(zip(STAT_NAMES, np.asarray(new.stats).tolist(), strict=True))
    host = builder.stats
    assert (stats["aborted"], stats["abort_declined"]) == (host.aborted, host.abort_declined)
    assert host.aborted + host.abort_declined == 1
    np.testing.assert_allclose(np.asarray(u_graph), u_host, atol=1e-3)
    # the report carries the test's numbers: the graph's check of keeping lane 1, and the
    # verdict "strictly better to go back"
    check = rep.abort_check
    assert check is not None and check.aborted == bool(host.aborted)
    assert check.aborted == (check.keep_excess < check.lane_change_excess)
    assert check.lane_change_excess > 0
    np.testing.assert_allclose(check.keep_excess, float(outcome.back_excess), rtol=1e-3)
