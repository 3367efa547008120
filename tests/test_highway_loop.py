"""MPC Builder in the real highway-env: short, seeded, CI-sized closed loops.

K = 256 MPPI samples, as the other highway loops of the suite (``closed_loop/``,
``planner/``): the builder's compiled steps are shared with them (one structure compiles
once per process), where K = 512 compiled a set of its own (~45 s on 2 cores)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("highway_env")

from benchmarks.experiment.conditions import PREVIOUS_OPTIONS  # noqa: E402
from mpcbuilder.driving import Command, SwitchStatus
from mpcbuilder.driving.envs import HighwayAdapter, HighwayConfig  # noqa: E402
from mpcbuilder.driving.envs.episode import LoopConfig, run_episode  # noqa: E402
from mpcbuilder.driving.envs.highway_setup import highway_builder  # noqa: E402
from mpcbuilder.driving.envs.metrics import summarize  # noqa: E402
from planner.base import FixedPlanner  # noqa: E402

LANES = np.array([0.0, 4.0, 8.0])


@pytest.fixture(scope="module")
def builder():
    return highway_builder(num_samples=256)


def _clear_around(adapter, lane: int, radius: float) -> None:
    """Remove the NPCs of ``lane`` within ``radius`` of the ego (a constructed scene)."""
    env = adapter.unwrapped
    ego = env.vehicle
    for v in list(env.road.vehicles):
        if v is ego:
            continue
        if v.lane_index[2] == lane and abs(v.position[0] - ego.position[0]) < radius:
            env.road.vehicles.remove(v)


def _place(adapter, dx: float, lane: int, speed: float):
    """Move one NPC to ``dx`` metres from the ego in ``lane`` at ``speed``."""
    env = adapter.unwrapped
    ego = env.vehicle
    npc = next(v for v in env.road.vehicles if v is not ego)
    npc.position = np.array([ego.position[0] + dx, 4.0 * lane])
    npc.heading = 0.0
    npc.speed = speed
    npc.lane_index = env.road.network.get_closest_lane_index(npc.position, npc.heading)
    npc.lane = env.road.network.get_lane(npc.lane_index)
    npc.target_lane_index = npc.lane_index
    npc.target_speed = speed
    return npc


def test_idle_in_congestion_without_collision():
    # K = 1024, the experiment's: seed 3 starts 7.6 m behind a leader that brakes hard, and
    # with the default ACC (a leader that may brake at 4 m/s^2) the d_safe violation is
    # 10-17 m for the first 2 s. With K = 256 MPPI finds no way out: the ego drifts to
    # y = 1.7 m while braking, steers back and touches the leader at step 52. With Table
    # I's constant-speed leader K = 256 evades across the line (y down to 0.76 m) instead.
    # The builder is the default before turned bodies, the iOCP margin and IDLE continuing
    # (IDLE never starts a lane change here, so the last plays no part). The scene is a
    # coin toss for every setting: over MPPI noise streams 0-4 (the key offset by 1000 n)
    # the ego collides on 2 of 5 with these settings (streams 1, 2; 0 passes 0.08 m from a
    # car), on 1 of 5 with turned bodies alone (stream 2) and on 2 of 5 with the default
    # (0, 1): docs/design/iocp.md. The numbers below are stream 0's with these settings.
    builder = highway_builder(num_samples=1024, **PREVIOUS_OPTIONS)
    adapter = HighwayAdapter(HighwayConfig())
    log = run_episode(
        adapter, FixedPlanner(Command.IDLE), builder, LoopConfig(max_steps=150), seed=3
    )
    m = summarize(log, LANES, 150)
    assert m["steps"] == 150 and not m["collision"] and not m["offroad"]
    # The IDLE target is infeasible at first, so the iOCP assists; the ego brakes at its
    # bound and evades across the line into lane 2 (y > 6 m for 46 steps, up to 7.33 m;
    # the bumper gap to the leader falls to 1.81 m), then returns to lane 1. It never
    # settles in lane 2, so the metric records no lane change; lane 2's bumper gaps while
    # it is across stay above 25 m.
    assert m["min_front_gap_m"] > 1.0
    # Blind to lanes, the closest approach is on the way back, not in lane 2: at step 83
    # the ego, turned by -0.148 rad, passes 0.08 m (bounding boxes) from lane 1's follower,
    # 5.05 m behind and 2.43 m aside, which the centre-to-centre keep-out ellipse allows.
    # SurroundingVehicles(heading=...) (turned_bodies) keeps 0.36 m here.
    assert 0.0 < m["min_clearance_m"] < 0.3
    arr = log.arrays()
    y, lane2 = arr["ego"][:, 1], arr["gaps"][:, 2, :]
    across = y > 6.0
    assert across.sum() >= 20, f"the evasion changed: max y {y.max():.2f}"
    assert m["lane_change_events"] == []
    assert lane2[across].min() > 5.0
    assert abs(y[-1] - 4.0) < 1.0  # back in lane 1
    # Cadence: a plan at t = 0, then after the iOCP steps (status 1) plus 30 control steps
    # (the first plan's iOCP phase lasts 50 steps here, hence 150 steps for three plans).
    status = log.arrays()["status"]
    assert int(np.sum(status[:40] == 1)) > 0  # the iOCP assisted the first plan
    plans = [d.step for d in log.decisions]
    assert plans[0] == 0 and len(plans) >= 3
    for a, b in zip(plans, plans[1:], strict=False):
        assert int(np.sum(status[a:b] != 1)) == 30


def _lane_change_scene(seed: int, gap_car_dx: float | None):
    adapter = HighwayAdapter(HighwayConfig(initial_lane=1, vehicles_count=20, n_behind=5))
    obs = adapter.reset(seed)
    _clear_around(adapter, lane=0, radius=60.0)
    _clear_around(adapter, lane=1, radius=30.0)
    if gap_car_dx is not None:
        _place(adapter, gap_car_dx, lane=0, speed=float(obs.ego[3]))
    return adapter


def _drive(adapter, builder, command, steps):
    obs = adapter.observe()
    builder.reset(obs)
    reports = []
    for _ in range(steps):
        u, rep = builder.step(obs, command)
        reports.append(rep)
        obs, info = adapter.step(float(u[0]), float(u[1]))
        assert not info.crashed
        if info.done:
            break
    return obs, reports


def test_lane_change_into_open_gap_completes(builder):
    adapter = _lane_change_scene(seed=1, gap_car_dx=None)
    obs, reports = _drive(adapter, builder, Command.LANE_LEFT, 80)
    assert reports[0].status is SwitchStatus.FEASIBLE
    done_at = next(
        i for i, r in enumerate(reports) if r.task.lane == 0 and not r.task.is_lane_change
    )
    assert done_at * adapter.dt < 3.0  # reached the target lane within 3 s
    assert abs(obs.ego[1] - 0.0) < 0.5
    assert builder.stats.completed == 1


def _drive_recorded(adapter, builder, command, steps):
    """Like :func:`_drive`, recording the status, y and lane 0's smaller bumper gap."""
    from mpcbuilder.driving.envs.gaps import lane_gaps

    obs = adapter.observe()
    builder.reset(obs)
    statuses, ys, gaps = [], [], []
    for _ in range(steps):
        u, rep = builder.step(obs, command)
        statuses.append(rep.status)
        obs, info = adapter.step(float(u[0]), float(u[1]))
        assert not info.crashed
        ys.append(obs.ego[1])
        gaps.append(lane_gaps(obs, 0).min_gap)
    return statuses, np.array(ys), np.array(gaps)


def test_lane_change_beside_a_car_at_the_same_speed_is_rejected():
    # A car alongside in the target lane at the ego's speed: the gap is closed now, and
    # 50 iOCP steps (2.5 s, the paper's n_max; the highway default is 100) of braking open
    # it to only ~2 m: rejected, the ego never leaves lane 1 (y within 0.5 m of its centre
    # throughout).
    builder = highway_builder(num_samples=256, n_max=50)
    adapter = _lane_change_scene(seed=1, gap_car_dx=1.0)
    statuses, ys, _ = _drive_recorded(adapter, builder, Command.LANE_LEFT, 70)
    assert statuses[:50] == [SwitchStatus.ASSISTED] * 50
    assert statuses[50] is SwitchStatus.REJECTED
    assert builder.stats.rejected == 1 and builder.stats.assisted == 0
    assert np.abs(ys - 4.0).max() < 0.5


def test_lane_change_beside_a_slower_car_is_assisted_then_safe(builder):
    # The car alongside is 8 m/s slower: while the iOCP holds the ego in its lane the car
    # drops behind, the switch becomes feasible within n_max (after about 27 steps), and
    # the ego changes lanes ahead of it with a bumper gap of at least 5 m (measured 8.5 m)
    # at every step its centre is in lane 0. It settles in lane 0 (the lane change
    # completes) after 113 steps (at K = 512: within 80).
    adapter = _lane_change_scene(seed=1, gap_car_dx=None)
    _place(adapter, 1.0, lane=0, speed=float(adapter.observe().ego[3]) - 8.0)
    statuses, ys, gaps = _drive_recorded(adapter, builder, Command.LANE_LEFT, 120)
    assert statuses[0] is SwitchStatus.ASSISTED
    first_feasible = statuses.index(SwitchStatus.FEASIBLE)
    assert 0 < first_feasible < 50
    assert builder.stats.assisted == 1 and builder.stats.rejected == 0
    assert builder.stats.completed == 1
    assert np.all(ys[:first_feasible] > 2.0)  # in lane 1 while the gap was closed
    across = ys < 2.0
    assert across.sum() >= 20, "the ego never crossed into lane 0"
    assert gaps[across].min() >= 5.0
    assert abs(ys[-1]) < 0.5  # settled in lane 0


def test_demo_runs_end_to_end(tmp_path):
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "examples" / "highway_demo.py"
    spec = importlib.util.spec_from_file_location("highway_demo", path)
    demo = importlib.util.module_from_spec(spec)
    sys.modules["highway_demo"] = demo
    spec.loader.exec_module(demo)
    summaries = demo.main(
        [
            "--steps",
            "60",
            "--out",
            str(tmp_path),
            "--frame-every",
            "3",
            "--samples",
            "256",
            "--no-warmup",
            "--cpus",
            "all",  # JAX already runs in this process: pinning now would be refused,
            "--small-loop-bytes",
            "keep",  # and so would XLA flags
        ]
    )
    summary = json.loads((tmp_path / "episode_0.json").read_text())
    from mpcbuilder.driving.envs.metrics import jsonable

    assert summary == json.loads(json.dumps(jsonable(summaries[0])))
    assert summary["seed"] == 0 and summary["steps"] == 60 and summary["planner"] == "offline"
    # Success is judged over the run's own length (here 3 s, as asked with --steps).
    assert summary["success"] is True and summary["sim_time_s"] == pytest.approx(3.0)
    assert summary["collision"] is False
    assert summary["planning_steps"] >= 2
    assert 20.0 < summary["travel_distance_m"] < 60 * 0.05 * 40.0
    lat = summary["controller_latency_ms"]
    assert 0.0 < lat["p50"] <= lat["p90"] <= lat["p99"] <= lat["max"]
    import imageio.v2 as imageio

    frames = imageio.mimread(tmp_path / "episode_0.gif")
    assert len(frames) == 20 and frames[0].shape[:2] == (200, 800)
    assert np.mean(frames[0][..., :3]) > 20  # not the black frames of SDL_VIDEODRIVER=dummy
    assert (tmp_path / "episode_0.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "summary.json").read_text())[0]["seed"] == 0
