"""``self_iocp="keep_lane"``: a lane change being executed that turned infeasible is solved
as it is, a kept lane is still assisted by ``iOCP(O, O)``, on the host builder and in the
graph (both schedules), with the same decision and input."""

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
from mpcbuilder.driving.closed_loop.tasks import TaskCode, initial_tasks
from mpcbuilder.driving.envs.highway_setup import highway_builder
from mpcbuilder.switcher import Mode
from tests.scene_sim import LANES, SceneSim, perceived

K = 256
EGO = [0.0, 4.0, 0.0, 25.0]
ALONGSIDE = [2.0, 0.0, 25.0, 0.0]  # in lane 0, 2 m ahead at the ego's speed
TOO_CLOSE = [9.0, 4.0, 20.0, 0.0]  # lane 1's leader, 9 m ahead and 5 m/s slower


def test_the_option_takes_three_values():
    with pytest.raises(ValueError, match="'keep_lane'"):
        MPCBuilder(self_iocp="keep_lanes")
    b = highway_builder(num_samples=K, self_iocp="keep_lane")
    assert b.self_iocp == "keep_lane" and b.switcher.self_iocp is True
    assert controller(b).self_iocp == "keep_lane"


def _lane_change(lane: int) -> TaskCode:
    return TaskCode(jnp.int32(1 if lane == 0 else 2), jnp.int32(lane), jnp.int32(1))


def test_only_a_lane_change_being_executed_loses_the_self_iocp():
    """Three episodes, every task infeasible (a car alongside in lane 0, lane 1's leader
    too close): executing a lane change to lane 0, keeping lane 1, and a switch to lane 0
    pending. Algorithm 2 solves the iOCP for all three (the default's in-graph steps are
    compared with the host's in test_loop.py); the option solves the lane change being
    executed as it is."""
    ctrl = controller(highway_builder(num_samples=K, self_iocp="keep_lane"))
    vehicles = jnp.array([ALONGSIDE, TOO_CLOSE])
    p = Perceived(jnp.array(EGO), vehicles, jnp.array([True, True]), jnp.asarray(LANES))
    keep = initial_tasks(jnp.int32(1))
    batch = [
        keep._replace(task=_lane_change(0), target=_lane_change(0)),
        keep,
        keep._replace(target=_lane_change(0)),
    ]
    stack = lambda xs: jax.tree.map(lambda *x: jnp.stack(x), *xs)  # noqa: E731
    tasks = stack(batch)
    states = stack([initial_solver_state(ctrl, jax.random.key(s)) for s in (1, 2, 3)])
    p = stack([p] * 3)
    u_sel, out_sel, _ = jax.jit(jax.vmap(lambda p, t, s: solve(ctrl, p, t, s)))(p, tasks, states)
    assert np.asarray(out_sel.feasible).tolist() == [False, False, False]
    assert np.asarray(out_sel.mode).tolist() == [Mode.PREV, Mode.IOCP, Mode.IOCP]
    u, out, _ = jax.jit(lambda p, t, s: solve_batch(ctrl, p, t, s, 4))(p, tasks, states)
    assert np.asarray(out.mode).tolist() == np.asarray(out_sel.mode).tolist()
    np.testing.assert_allclose(np.asarray(u), np.asarray(u_sel), atol=1e-5)


@pytest.mark.parametrize(
    "self_iocp, status", [(True, SwitchStatus.ASSISTED), ("keep_lane", SwitchStatus.INFEASIBLE)]
)
def test_the_host_and_the_graph_solve_the_same_step(self_iocp, status):
    """The host builder executes a lane change to lane 0; then a car is alongside in lane
    0. The host's step is assisted by iOCP(O_LC, O_LC) (Algorithm 2) or solved as it is
    (the option), and then aborted either way. Under the option the in-graph step, given
    the host's solver state and the same observation, picks the same solve and input
    (the default's is compared with the host's in test_loop.py)."""
    sim = SceneSim(EGO, [[60.0, 4.0, 25.0, 0.0]])
    builder = highway_builder(num_samples=K, self_iocp=self_iocp)
    builder.reset(sim.obs(), key=5)
    u, rep = builder.step(sim.obs(), Command.LANE_LEFT)
    assert rep.status is SwitchStatus.FEASIBLE and builder.task == Task(Command.LANE_LEFT, 0, 1)
    sim.step(u)
    state = jax.tree.map(jnp.asarray, builder.solver_state)
    sim.vehicles = np.vstack([np.array(ALONGSIDE) + [sim.ego[0], 0, 0, 0], sim.vehicles])
    obs = sim.obs()
    u_host, rep = builder.step(obs)
    assert rep.status is status and not rep.switching
    assert rep.violation is not None and builder.stats.aborted == 1
    assert builder.task == builder.target == Task.keep(1)
    if self_iocp is True:
        return

    ctrl = controller(builder)
    tasks = initial_tasks(jnp.int32(1))._replace(task=_lane_change(0), target=_lane_change(0))
    u_graph, outcome, _ = jax.jit(lambda p, t, s: solve(ctrl, p, t, s))(
        perceived(obs), tasks, state
    )
    assert int(outcome.mode) == Mode.PREV
    np.testing.assert_allclose(np.asarray(u_graph), u_host, atol=1e-3)
