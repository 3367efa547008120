"""The in-graph closed loop against the highway-env loop, its two solve schedules, and its
one compilation."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("highway_env")

from mpcbuilder.driving.batched import Perceived  # noqa: E402
from mpcbuilder.driving.closed_loop import (  # noqa: E402
    controller,
    episode_logs,
    loop_settings,
    run_episodes,
)
from mpcbuilder.driving.closed_loop.control import (  # noqa: E402
    initial_solver_state,
    iocp_chunk,
    slice_episodes,
    solve,
    solve_batch,
)
from mpcbuilder.driving.closed_loop.tasks import TaskCode, initial_tasks  # noqa: E402
from mpcbuilder.driving.envs import HighwayAdapter, HighwayConfig  # noqa: E402
from mpcbuilder.driving.envs.episode import LoopConfig, run_episode  # noqa: E402
from mpcbuilder.driving.envs.highway_setup import highway_builder  # noqa: E402
from mpcbuilder.driving.traffic import scene_from_env  # noqa: E402
from mpcbuilder.switch_step import Mode  # noqa: E402
from planner.hurried import HurriedDriverPlanner  # noqa: E402
from planner.hurried_jax import graph_planner  # noqa: E402

STEPS = 150
TRACES = []


def _counted(settings, planner, ctrl, road, scenes, seeds, noise_scale):
    TRACES.append(1)  # runs once per trace
    # The noise scale is a traced number, so a poisoned controller (NaN) reuses the
    # compiled program (MPPIParams refuses a NaN noise_std given as a concrete number).
    ctrl = jax.tree_util.tree_map_with_path(
        lambda path, x: x * noise_scale if "noise_std" in jax.tree_util.keystr(path) else x, ctrl
    )
    return run_episodes(settings, planner, ctrl, road, scenes, seeds)


_RUN = jax.jit(_counted)


def RUN(*args, noise_scale=1.0):  # noqa: N802 (the compiled program, as the tests name it)
    return _RUN(*args, jnp.float32(noise_scale))


def _scenes(seeds):
    adapter = HighwayAdapter(HighwayConfig())
    scenes = []
    for seed in seeds:
        adapter.reset(seed)
        scene, road = scene_from_env(adapter.unwrapped)
        scenes.append(scene)
    adapter.close()
    return jax.tree.map(lambda *x: jnp.stack(x), *scenes), road


#: The builder of this module's comparisons: Table I's constant-speed leader for the ACC.
#: The engines are compared where the ACC is rarely at its bound; under the default ACC
#: (a leader braking at 4 m/s^2, engaged at the safety distance) the constraints are active
#: more often, MPPI's weights amplify float32-against-float64 traffic differences, and on
#: seed 100 the paths part by 1 cm at step 66 and a planning step moves at step 131
#: (measured at commit cf6f73a, when that ACC became the default).
PAPER_ACC = {"literal": ("braking_leader",)}


@pytest.fixture(scope="module")
def loop():
    builder = highway_builder(**PAPER_ACC)
    settings = dataclasses.replace(loop_settings(HighwayConfig(), "mpcbuilder"), n_steps=STEPS)
    return settings, controller(builder)


def test_the_loop_drives_the_highway_env_loops_episode(loop):
    """Same seed, same scene, same MPPI key: the in-graph episode is the host's for the
    first 150 steps (7.5 s), with the planner's decisions, the builder's counts and the
    ego's path (float32 traffic against highway-env's float64: sub-centimetre)."""
    settings, ctrl = loop
    seeds = [100]
    scenes, road = _scenes(seeds)
    planner = graph_planner(HurriedDriverPlanner())
    out = RUN(settings, planner, ctrl, road, scenes, jnp.asarray(seeds))
    logs = episode_logs(*out, seeds=seeds, method="mpcbuilder", dt=0.05)
    lane_changes = 0
    for log, seed in zip(logs, seeds, strict=True):
        host = run_episode(
            HighwayAdapter(HighwayConfig()),
            HurriedDriverPlanner(),
            highway_builder(**PAPER_ACC),
            LoopConfig(max_steps=STEPS),
            seed=seed,
        )
        assert len(log.u) == len(host.u) == STEPS
        assert [(d.step, d.command) for d in log.decisions] == [
            (d.step, d.command) for d in host.decisions
        ]
        assert [d.unsafe_at_decision for d in log.decisions] == [
            d.unsafe_at_decision for d in host.decisions
        ]
        assert log.builder_stats == host.builder_stats
        assert log.task_lane == host.task_lane and log.status == host.status
        dev = np.abs(np.array(log.ego)[:, :2] - np.array(host.ego)[:, :2]).max()
        assert dev < 0.01, f"seed {seed}: the paths part by {dev:.4f} m"
        np.testing.assert_allclose(np.array(log.gaps), np.array(host.gaps), atol=0.05)
        lane_changes += host.builder_stats["lane_change_requests"]
    assert lane_changes >= 2  # seed 100 changes lanes twice in these 7.5 s: no straight drive


def test_numbers_do_not_recompile(loop):
    """Other seeds, scenes and planner numbers reuse the compiled episode program."""
    settings, ctrl = loop
    scenes, road = _scenes([100])
    _ = RUN(settings, graph_planner(HurriedDriverPlanner()), ctrl, road, scenes, jnp.asarray([100]))
    before = len(TRACES)
    scenes, road = _scenes([7])
    reckless = graph_planner(HurriedDriverPlanner(recklessness=1.0))
    out = RUN(settings, reckless, ctrl, road, scenes, jnp.asarray([7]))
    jax.block_until_ready(out[0].step)
    assert len(TRACES) == before
    # A controller that returns NaN: the episode is no result (the host adapter raises on
    # a non-finite action), and it is recorded as failed at the first step.
    out = RUN(settings, reckless, ctrl, road, scenes, jnp.asarray([7]), noise_scale=float("nan"))
    assert len(TRACES) == before
    final, records = out[0], out[1]
    assert bool(final.failed[0]) and int(np.asarray(records.alive[0]).sum()) <= 1
    assert episode_logs(*out, seeds=[7], method="mpcbuilder", dt=0.05) == [None]


def _switching_batch():
    """Four episodes one step into a lane change to lane 0 whose gap is taken by a car
    alongside (infeasible): at count 0 and 3 (the iOCP), at count n_max (rejected:
    O_prev), and one changing into the clear lane 2 (feasible: the target)."""
    builder = highway_builder(num_samples=256)
    ctrl = controller(builder)
    ego = jnp.array([0.0, 4.0, 0.0, 25.0])
    blocked = jnp.array([[2.0, 0.0, 25.0, 0.0], [60.0, 4.0, 25.0, 0.0]])
    p = Perceived(ego, blocked, jnp.array([True, True]), jnp.array([0.0, 4.0, 8.0]))
    tasks = initial_tasks(jnp.int32(1))
    to = lambda lane: TaskCode(jnp.int32(1 if lane == 0 else 2), jnp.int32(lane), jnp.int32(1))  # noqa: E731
    batch = [
        tasks._replace(target=to(0)),
        tasks._replace(target=to(0), n_iocp=jnp.int32(3)),
        tasks._replace(target=to(0), n_iocp=ctrl.n_max),
        tasks._replace(target=to(2)),
    ]
    stack = lambda xs: jax.tree.map(lambda *x: jnp.stack(x), *xs)  # noqa: E731
    keys = [jax.random.key(s) for s in (1, 2, 3, 4)]
    states = stack([initial_solver_state(ctrl, k) for k in keys])
    return ctrl, stack([p] * 4), stack(batch), states


def test_the_gather_schedule_is_the_select_schedule():
    ctrl, p, tasks, states = _switching_batch()
    chunks = (1, 4)  # two chunks of one; one padded chunk

    # One program for the three schedules: one compilation (~25 s on 2 cores) instead of
    # three (~36 s); each is still its own computation on the same inputs.
    @jax.jit
    def schedules(p, t, s):
        select = jax.vmap(lambda p, t, s: solve(ctrl, p, t, s))(p, t, s)
        return select, [solve_batch(ctrl, p, t, s, chunk) for chunk in chunks]

    (u_sel, out_sel, new_sel), gathered = schedules(p, tasks, states)
    assert np.asarray(out_sel.mode).tolist() == [Mode.IOCP, Mode.IOCP, Mode.PREV, Mode.TARGET]
    for u, out, new in gathered:
        assert np.asarray(out.mode).tolist() == np.asarray(out_sel.mode).tolist()
        np.testing.assert_allclose(np.asarray(u), np.asarray(u_sel), atol=1e-5)
        np.testing.assert_allclose(np.asarray(new.nominal), np.asarray(new_sel.nominal), atol=1e-5)


def _gather_chunks(ctrl, p, tasks, states, chunk=None):
    """The chunk sizes of the gather's while loops in ``solve_batch``'s program."""
    jaxpr = jax.make_jaxpr(lambda p, t, s: solve_batch(ctrl, p, t, s, chunk))(p, tasks, states)
    sizes = set()
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "while":
            for inner in eqn.params["body_jaxpr"].eqns:
                if inner.primitive.name == "dynamic_slice":
                    sizes.add(inner.params["slice_sizes"])
    return sizes


def test_the_iocp_chunk_default_is_two_on_a_cpu_and_one_slice_elsewhere():
    # 8192 samples a slice: 8 episodes at K = 1024, 2 at K = 4096, never fewer than 1
    assert [slice_episodes(k) for k in (256, 1024, 4096, 8192, 16384)] == [32, 8, 2, 1, 1]
    assert [iocp_chunk(k, "gpu") for k in (1024, 4096)] == [8, 2]
    assert iocp_chunk(1024, "cpu") == 2 and iocp_chunk(4096, "cpu") == 2
    ctrl, p, tasks, states = _switching_batch()  # B = 4, K = 256: 2 on a CPU, else all 4
    default = (2,) if jax.default_backend() == "cpu" else (4,)
    assert _gather_chunks(ctrl, p, tasks, states) == {default}
    assert _gather_chunks(ctrl, p, tasks, states, chunk=4) == {(4,)}
    assert _gather_chunks(ctrl, p, tasks, states, chunk=9) == {(4,)}  # at most the batch
