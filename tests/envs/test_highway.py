"""The highway-env adapter on the real simulator (small scenes, a few seconds each)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpcbuilder.driving.commands import Command
from mpcbuilder.driving.envs.gaps import lane_gaps
from mpcbuilder.driving.envs.highway import HighwayAdapter, HighwayConfig, PixelTransform
from mpcbuilder.primitives.bicycle import KinematicBicycle

EMPTY = HighwayConfig(vehicles_count=0, n_behind=0)  # the ego alone: nothing to hit


def _ground_truth(adapter: HighwayAdapter) -> np.ndarray:
    return np.array([[*v.position, v.heading, v.speed] for v in adapter.unwrapped.road.vehicles])


@pytest.mark.parametrize(
    ("state", "control"),
    [
        ((100.0, 4.0, 0.0, 25.0), (2.0, 0.0785)),
        ((50.0, 2.5, 0.1, 20.0), (-3.5, -0.3)),
        ((80.0, 6.0, -0.2, 12.0), (4.9, 0.7)),
        ((120.0, 0.5, 0.05, 30.0), (0.0, 0.2)),
    ],
)
def test_one_step_is_one_bicycle_euler_step(state, control):
    adapter = HighwayAdapter(EMPTY)
    adapter.reset(seed=0)
    ego = adapter.unwrapped.vehicle
    ego.position = np.array(state[:2], dtype=np.float64)
    ego.heading, ego.speed = state[2], state[3]

    obs, info = adapter.step(*control)

    # jax.experimental.enable_x64 is gone in this JAX; jax.enable_x64 is its replacement.
    with jax.enable_x64(True):
        model = KinematicBicycle()
        x = {
            k: jnp.asarray(s, jnp.float64)
            for k, s in zip(("x", "y", "theta", "v"), state, strict=True)
        }
        f = model.dynamics(x, jnp.asarray(control, jnp.float64))
        expected = np.array([float(x[k] + f[k] * adapter.dt) for k in ("x", "y", "theta", "v")])
    assert not info.clipped and not info.crashed
    np.testing.assert_allclose(obs.ego, expected, rtol=0, atol=1e-6)


def test_traffic_behind_the_ego_at_reset():
    adapter = HighwayAdapter(HighwayConfig())  # the paper's scene: 40 others, 10 behind
    obs = adapter.reset(seed=3)
    x_ego = obs.ego[0]
    others = adapter.unwrapped.road.vehicles[1:]
    assert adapter.unwrapped.road.vehicles[0] is adapter.unwrapped.vehicle
    assert len(others) == 40
    assert sum(v.position[0] < x_ego for v in others) == 10
    # The observation sees them too (all within the 200 m perception range).
    assert np.sum(obs.vehicles[:, 0] < x_ego) == 10
    assert np.all(np.hypot(*(obs.vehicles[:, :2] - obs.ego[:2]).T) <= 200.0)
    # Stock behaviour for comparison: nobody behind.
    stock = HighwayAdapter(HighwayConfig(vehicles_count=20, n_behind=0)).reset(seed=3)
    assert np.sum(stock.vehicles[:, 0] < stock.ego[0]) == 0


def test_same_seed_same_scene_and_evolution():
    config = HighwayConfig(vehicles_count=20, n_behind=5)
    runs = []
    for _ in range(2):
        adapter = HighwayAdapter(config)
        obs = adapter.reset(seed=7)
        states = [_ground_truth(adapter)]
        for k in range(40):
            obs, info = adapter.step(-1.0 + 0.05 * k, 0.02 * math.sin(k / 5))
            states.append(_ground_truth(adapter))
            if info.done:
                break
        runs.append(np.stack(states))
    np.testing.assert_array_equal(runs[0], runs[1])
    other = HighwayAdapter(config)
    other.reset(seed=8)
    assert not np.array_equal(_ground_truth(other), runs[0][0])


def test_reset_without_seed_counts_up_from_config_seed():
    adapter = HighwayAdapter(HighwayConfig(vehicles_count=5, n_behind=1, seed=100))
    adapter.reset()
    adapter.reset()
    assert adapter.seed == 101
    adapter.reset(seed=5)
    assert adapter.seed == 5


def test_action_scaling_and_range_policy():
    adapter = HighwayAdapter(EMPTY)
    action, clipped = adapter.to_env_action(2.5, math.pi / 8)
    np.testing.assert_allclose(action, [0.5, 0.5], atol=1e-15)
    assert not clipped
    action, clipped = adapter.to_env_action(7.0, -1.0)
    np.testing.assert_allclose(action, [1.0, -1.0])
    assert clipped
    with pytest.raises(ValueError, match="finite"):
        adapter.to_env_action(float("nan"), 0.0)
    strict = HighwayAdapter(HighwayConfig(vehicles_count=0, n_behind=0, out_of_range="raise"))
    with pytest.raises(ValueError, match="out of range"):
        strict.to_env_action(5.5, 0.0)
    # What highway-env applies is what was asked for.
    adapter.reset(seed=0)
    _, info = adapter.step(2.5, -0.1)
    assert info.applied == pytest.approx((2.5, -0.1), abs=1e-12)
    _, info = adapter.step(9.0, 0.0)
    assert info.clipped and info.applied[0] == pytest.approx(5.0)


def test_offroad_terminates_and_stepping_after_the_end_raises():
    adapter = HighwayAdapter(HighwayConfig(vehicles_count=0, n_behind=0, initial_lane=2))
    adapter.reset(seed=0)
    info = None
    for _ in range(60):  # 3 s of full right steering
        _, info = adapter.step(0.0, math.pi / 4)
        if info.done:
            break
    assert info.offroad and info.terminated and not info.crashed and not info.truncated
    with pytest.raises(RuntimeError, match="over"):
        adapter.step(0.0, 0.0)


def test_crash_is_detected():
    adapter = HighwayAdapter(HighwayConfig(vehicles_count=15, n_behind=0))
    adapter.reset(seed=1)
    info = None
    for _ in range(200):  # full throttle in congestion rear-ends within a few seconds
        _, info = adapter.step(5.0, 0.0)
        if info.done:
            break
    assert info.crashed and info.terminated


def test_episode_is_exactly_1000_steps_of_50_s():
    adapter = HighwayAdapter(EMPTY)
    adapter.reset(seed=0)
    assert adapter.n_steps == 1000
    for k in range(1, 1001):
        _, info = adapter.step(0.0, 0.0)
        assert info.truncated == (k == 1000)
    assert info.time == 50.0 and info.step == 1000 and adapter.done


def test_lane_gaps_agree_with_highway_env_neighbours():
    adapter = HighwayAdapter(HighwayConfig())
    obs = adapter.reset(seed=2)
    for _ in range(10):
        obs, _ = adapter.step(0.0, 0.0)
    road, ego = adapter.unwrapped.road, adapter.unwrapped.vehicle
    for lane in range(3):
        front, rear = road.neighbour_vehicles(ego, ("0", "1", lane))
        gaps = lane_gaps(obs, lane)
        assert adapter.lane_gaps(lane).min_gap == gaps.min_gap
        pairs = ((front, gaps.leader, gaps.front_gap), (rear, gaps.follower, gaps.rear_gap))
        for veh, found, gap in pairs:
            assert (veh is None) == (found is None)
            if veh is not None:
                np.testing.assert_allclose(found[:2], veh.position)
                assert gap == pytest.approx(abs(veh.position[0] - ego.position[0]) - 5.0)
    g = lane_gaps(obs, obs.ego_lane)
    closing = obs.ego[3] * math.cos(obs.ego[2]) - g.leader[2]
    assert g.ttc_front == (g.front_gap / closing if closing > 0 else math.inf)


def test_discrete_mode_lane_change():
    config = HighwayConfig(vehicles_count=0, n_behind=0, discrete=True, initial_lane=1)
    adapter = HighwayAdapter(config)
    obs = adapter.reset(seed=0)
    assert adapter.dt == 1.0 and adapter.n_steps == 50 and obs.ego_lane == 1
    with pytest.raises(RuntimeError, match="step_command"):
        adapter.step(0.0, 0.0)
    obs, info = adapter.step_command(Command.LANE_LEFT)
    obs, info = adapter.step_command(Command.IDLE)
    assert obs.ego_lane == 0 and abs(obs.ego[1]) < 0.5 and info.time == 2.0
    assert Command.LANE_LEFT not in adapter.available_commands()
    obs, _ = adapter.step_command(Command.FASTER)
    obs, _ = adapter.step_command(Command.IDLE)
    assert obs.ego[3] == pytest.approx(30.0, abs=0.5)


def test_render_green_ego_at_the_transformed_position():
    config = HighwayConfig(vehicles_count=5, n_behind=1, render=True, discrete=True)
    adapter = HighwayAdapter(config)
    obs = adapter.reset(seed=0)
    frame = adapter.render()
    assert frame.shape == (200, 800, 3) and frame.dtype == np.uint8 and frame.mean() > 0
    col, row = adapter.pixel_transform()(obs.ego[:2]).round().astype(int)
    assert (col, row) == (400, 100)
    assert tuple(frame[row, col]) == (50, 200, 0)  # green, also for the MDPVehicle ego
    tf = adapter.pixel_transform()
    np.testing.assert_allclose(tf.inverse(tf([[3.0, 4.0]])), [[3.0, 4.0]])
    _, info = adapter.step_command(Command.IDLE, record_frames=True)
    assert len(info.frames) == 19 and info.frames[0].shape == frame.shape
    with_image = HighwayAdapter(
        HighwayConfig(vehicles_count=5, n_behind=1, render=True, image_in_observation=True)
    )
    assert with_image.reset(seed=0).image.shape == frame.shape
    with pytest.raises(RuntimeError, match="render=True"):
        HighwayAdapter(EMPTY).render()


def test_pixel_transform_matches_highway_env_convention():
    tf = PixelTransform(center=(100.0, 4.0), scaling=5.0, width=800, height=200)
    np.testing.assert_allclose(tf.origin, [20.0, -16.0])
    np.testing.assert_allclose(tf([[100.0, 4.0], [100.0, 8.0]]), [[400, 100], [400, 120]])


def test_observation_is_ground_truth_with_slip_velocity():
    adapter = HighwayAdapter(HighwayConfig(perception_range=100.0))
    adapter.reset(seed=4)
    for _ in range(20):
        obs, _ = adapter.step(-0.5, 0.0)
    ego = adapter.unwrapped.vehicle
    np.testing.assert_array_equal(obs.ego, [*ego.position, ego.heading, ego.speed])
    np.testing.assert_array_equal(obs.lane_centers, [0.0, 4.0, 8.0])
    assert obs.lane_width == 4.0 and obs.time == 1.0
    near = [
        v
        for v in adapter.unwrapped.road.vehicles[1:]
        if np.linalg.norm(v.position - ego.position) <= 100.0
    ]
    assert len(obs.vehicles) == len(near) < 40
    braking = 0
    for v in near:
        i = np.flatnonzero(obs.vehicles[:, 0] == v.position[0])[0]
        course = v.heading + np.arctan(0.5 * np.tan(v.action["steering"]))
        np.testing.assert_allclose(
            obs.vehicles[i], [*v.position, *(v.speed * np.array([np.cos(course), np.sin(course)]))]
        )
        # the acceleration of the same row is the one the car applied in the last frame
        assert obs.accelerations[i] == v.action["acceleration"]
        braking += v.action["acceleration"] < 0
    assert obs.accelerations.shape == (len(near),) and braking > 0
