"""The JAX traffic (``mpcbuilder.driving.traffic``) against the real highway-env 1.12.

Each seed's scene is read from the project's environment after ``reset`` and driven for 10 s
(200 frames) both by highway-env's ``env.step`` and by :func:`~mpcbuilder.driving.traffic.rollout`,
the ego by the same fixed action sequence (through ``ContinuousAction``'s own ``lmap``).
float64 runs inside ``jax.enable_x64(True)``, so the other tests keep float32.
"""

from __future__ import annotations

import numpy as np
import pytest

jax = pytest.importorskip("jax")
pytest.importorskip("highway_env")

import jax.numpy as jnp  # noqa: E402
from highway_env import utils  # noqa: E402

from mpcbuilder.driving import traffic as T  # noqa: E402
from mpcbuilder.driving.envs.highway_config import HighwayConfig  # noqa: E402
from mpcbuilder.driving.envs.highway_gym import TrafficAroundEgoEnv  # noqa: E402
from mpcbuilder.driving.traffic.lanes import neighbours  # noqa: E402

SEEDS = (0, 1, 2)
FRAMES = 200
CONFIG = HighwayConfig()


def env_actions(frames: int = FRAMES) -> np.ndarray:
    """The ego's normalised actions: accelerate gently, swerve right and back once."""
    u = np.zeros((frames, 2))
    u[:, 0] = 0.3
    u[20:40, 1] = 0.04
    u[40:60, 1] = -0.04
    return u


def si_actions(u: np.ndarray) -> np.ndarray:
    """What ``ContinuousAction.get_action`` hands the ego: highway-env's ``lmap``."""
    acc, steer = CONFIG.acceleration_range, CONFIG.steering_range
    return np.array(
        [[utils.lmap(a, [-1, 1], acc), utils.lmap(d, [-1, 1], steer)] for a, d in np.clip(u, -1, 1)]
    )


_state = T.env_states


@pytest.fixture(scope="module")
def episodes():
    """Per seed: the env after reset (to read scenes from) and highway-env's trajectory."""
    out = {}
    for seed in SEEDS:
        env = TrafficAroundEgoEnv(scenario=CONFIG)
        env.reset(seed=seed)
        with jax.enable_x64(True):
            scene64, road64 = T.scene_from_env(env)
        scene32, road32 = T.scene_from_env(env)
        vehicles = list(env.road.vehicles)
        initial = _state(vehicles)
        traj = []
        for action in env_actions():
            env.step(action)
            traj.append(_state(vehicles))
        env.close()
        out[seed] = dict(
            scene64=(scene64, road64),
            scene32=(scene32, road32),
            initial=initial,
            ref=np.stack(traj),
        )
    return out


def _events(initial: np.ndarray, traj: np.ndarray) -> dict[str, np.ndarray]:
    """Frames x slots of lane changes, aborts and crashes, read off (T, N, 7) states."""
    before = np.concatenate([initial[None], traj[:-1]])
    moved = traj[..., 5] != before[..., 5]
    free = before[..., 4] == before[..., 5]
    crash = (traj[..., 6] > 0) & ~(before[..., 6] > 0)
    events = {"lane_change": moved & free, "abort": moved & ~free, "crash": crash}
    events["lane_change"][:, 0] = events["abort"][:, 0] = False  # the ego has no target lane
    return events


def _as_states(traj) -> np.ndarray:
    fields = (traj.x, traj.y, traj.heading, traj.speed, traj.lane, traj.target_lane, traj.crashed)
    return np.stack([np.asarray(f, dtype=np.float64) for f in fields], axis=-1)


_rollout = jax.jit(T.rollout, static_argnames="partners")


def _run(scene, road, frames: int = FRAMES):
    u = jnp.asarray(si_actions(env_actions(frames)), scene.x.dtype)
    _, (traj, info) = _rollout(scene, road, u)
    return _as_states(traj), info


def _check_events(ep, states, info) -> dict[str, int]:
    ref_events = _events(ep["initial"], ep["ref"])
    counts = {}
    for name, expected in ref_events.items():
        got = np.asarray(getattr(info, name))
        bad = np.argwhere(got != expected)
        assert bad.size == 0, f"{name} differs at (frame, slot) {bad[:5].tolist()}"
        counts[name] = int(expected.sum())
    assert np.array_equal(states[..., 4], ep["ref"][..., 4]), "lane index differs"
    assert np.array_equal(states[:, 1:, 5], ep["ref"][:, 1:, 5]), "NPC target lane differs"
    assert np.array_equal(states[..., 6], ep["ref"][..., 6]), "crash flag differs"
    assert int(np.asarray(info.missed).sum()) == 0
    return counts


def test_float64_equals_highway_env(episodes):
    totals = {"lane_change": 0, "abort": 0, "crash": 0}
    with jax.enable_x64(True):
        for seed in SEEDS:
            ep = episodes[seed]
            states, info = _run(*ep["scene64"])
            assert states.dtype == np.float64 and info.crash.dtype == bool
            err = np.abs(states[..., :4] - ep["ref"][..., :4]).max(axis=(0, 1))
            assert np.all(err < 1e-9), f"seed {seed}: max |error| (x, y, psi, v) = {err}"
            for k, v in _check_events(ep, states, info).items():
                totals[k] += v
    # The comparison covers every mechanism: MOBIL, aborts, crashes (ego and impacts).
    assert totals["lane_change"] >= 10 and totals["abort"] >= 1 and totals["crash"] >= 2, totals


def test_float32_within_centimetres(episodes):
    for seed in SEEDS:
        ep = episodes[seed]
        scene, road = ep["scene32"]
        assert scene.x.dtype == jnp.float32
        states, info = _run(scene, road)
        err = np.abs(states[..., :2] - ep["ref"][..., :2]).max()
        assert err < 0.03, f"seed {seed}: float32 position error {err} m"
        _check_events(ep, states, info)


def test_vmap_over_scenes_equals_one_by_one():
    keys = jax.random.split(jax.random.key(3), 8)
    scenes = jax.vmap(T.random_scene)(keys)
    road = T.make_road()
    u = jnp.tile(jnp.array([[0.5, 0.0]]), (100, 1))
    batched = jax.jit(jax.vmap(T.rollout, (0, None, None)))
    final_b, (traj_b, info_b) = batched(scenes, road, u)
    assert final_b.x.shape == (8, 41) and traj_b.x.shape == (8, 100, 41)
    for b in range(8):
        one = jax.tree.map(lambda a, b=b: a[b], scenes)
        _, (traj, info) = _rollout(one, road, u)
        for name in ("x", "y", "heading", "speed"):
            np.testing.assert_allclose(getattr(traj_b, name)[b], getattr(traj, name), atol=1e-4)
        for name in ("lane", "target_lane", "crashed"):
            np.testing.assert_array_equal(getattr(traj_b, name)[b], getattr(traj, name))
    assert int(info_b.lane_change.sum()) > 0


def test_new_scene_numbers_do_not_recompile(episodes):
    traces = []

    def counted(scene, road, u):
        traces.append(1)
        return T.rollout(scene, road, u)

    run = jax.jit(counted)
    u = jnp.zeros((20, 2))
    scenes = [episodes[s]["scene32"] for s in SEEDS]
    scenes.append((T.random_scene(jax.random.key(5)), T.make_road()))
    scenes.append((T.with_ego_target_speed(scenes[0][0], 25.0), T.make_road(speed_limit=33.0)))
    for scene, road in scenes:
        jax.block_until_ready(run(scene, road, u))
    assert len(traces) == 1
    # ... and the counter does see a new structure (20 slots instead of 41).
    small = jax.tree.map(lambda a: a[:20], scenes[0][0])
    run(small, scenes[0][1], u)
    assert len(traces) == 2


def _cut_ins_ahead_of_ego(scene, road, frames: int = FRAMES) -> int:
    """Lane changes that put an NPC directly in front of the ego (the ego its new follower)."""
    _, (traj, info) = _rollout(scene, road, jnp.zeros((frames, 2)))
    before = jax.tree.map(lambda a0, a: jnp.concatenate([a0[None], a[:-1]]), scene, traj)
    rear = jax.vmap(lambda s, t: neighbours(s, road, t)[1])(before, traj.target_lane)
    return int(np.sum(np.asarray(info.lane_change) & (np.asarray(rear) == 0)))


def test_ego_target_speed_lets_npcs_cut_in():
    env = TrafficAroundEgoEnv(scenario=CONFIG)
    env.reset(seed=7)
    scene, road = T.scene_from_env(env)
    env.close()
    # highway-env's quirk: the ego without a target speed is predicted to brake ~1e13 m/s^2.
    from mpcbuilder.driving.traffic.idm import acceleration

    quirk = acceleration(scene, road, scene.delta[1], jnp.array(0), jnp.array(-1))
    assert float(quirk) < -1e12
    assert _cut_ins_ahead_of_ego(scene, road) == 0
    assert _cut_ins_ahead_of_ego(T.with_ego_target_speed(scene, 25.0), road) >= 1


def test_random_spawn_follows_highway_env_distributions():
    cfg = T.SpawnConfig()
    scenes = jax.jit(jax.vmap(T.random_scene, (0, None)), static_argnums=1)(
        jax.random.split(jax.random.key(11), 64), cfg
    )
    x, y, v = np.asarray(scenes.x), np.asarray(scenes.y), np.asarray(scenes.speed)
    npc = slice(1, None)
    assert np.all((v[:, npc] >= 21) & (v[:, npc] <= 24)) and np.all(v[:, 0] == 25)
    assert np.all((scenes.delta[:, npc] >= 3.5) & (scenes.delta[:, npc] <= 4.5))
    assert set(np.unique(y).tolist()) == {0.0, 4.0, 8.0}
    np.testing.assert_allclose(
        scenes.timer[:, npc], np.mod((x + y)[:, npc] * np.pi, 1.0), atol=1e-3
    )
    # Draw order: 10 NPCs, the ego, 30 NPCs, each ahead of all before it by offset * U(0.9, 1.1).
    order = np.concatenate([np.arange(1, 11), [0], np.arange(11, 41)])
    xs, vs = x[:, order], v[:, order]
    offset = 0.5 * (12 + vs) * np.exp(-5 / 40 * 3)
    ratio = np.diff(xs, axis=1) / offset[:, 1:]
    assert np.all((ratio > 0.9 - 1e-4) & (ratio < 1.1 + 1e-4))
    assert np.all(np.abs(xs[:, 0] / offset[:, 0] - 4.0) <= 0.1 + 1e-4)
    assert 0.2 < np.mean(y == 4.0) < 0.45  # lanes uniform


# -- the two order effects, on hand-made scenes against highway-env's own Road ------------


def _hand_road(rows):
    """A highway-env Road with an ego (plain Vehicle, far ahead) and IDM cars.

    ``rows``: (x, y, speed, lane, target lane, target speed, timer) per NPC, in list order.
    """
    from highway_env.road.road import Road, RoadNetwork
    from highway_env.vehicle.behavior import IDMVehicle
    from highway_env.vehicle.kinematics import Vehicle

    network = RoadNetwork.straight_road_network(3, speed_limit=30)
    road = Road(network=network, np_random=np.random.RandomState(0))
    road.vehicles.append(Vehicle(road, [2000.0, 0.0], 0.0, 25.0))
    for x, y, v, lane, target, v0, timer in rows:
        npc = IDMVehicle(road, [x, y], 0.0, v, ("0", "1", target), v0, timer=timer)
        assert npc.lane_index[2] == lane
        road.vehicles.append(npc)
    return road


def _compare_hand_scene(rows, frames):
    """Run highway-env's Road and the port side by side; return the port's events."""
    from types import SimpleNamespace

    road = _hand_road(rows)
    with jax.enable_x64(True):
        scene, jroad = T.scene_from_env(SimpleNamespace(road=road))
        _, (traj, info) = _rollout(scene, jroad, jnp.zeros((frames, 2)), partners=None)
        vehicles = list(road.vehicles)
        for t in range(frames):
            road.act()
            road.step(1 / 20)
            ref = _state(vehicles)
            got = np.stack([np.asarray(traj.x[t]), np.asarray(traj.y[t])], axis=-1)
            assert np.abs(got - ref[:, :2]).max() < 1e-9, f"frame {t}"
            assert np.array_equal(np.asarray(traj.target_lane[t])[1:], ref[1:, 5]), f"frame {t}"
            assert np.array_equal(np.asarray(traj.crashed[t]), ref[:, 6] > 0), f"frame {t}"
            pending = np.array([v.impact is not None for v in vehicles])
            assert np.array_equal(np.asarray(traj.has_impact[t]), pending), f"frame {t}"
            impact = np.array([v.impact if v.impact is not None else (0.0, 0.0) for v in vehicles])
            got = np.stack([traj.impact_x[t], traj.impact_y[t]], axis=-1)
            np.testing.assert_allclose(got, impact, atol=1e-12, err_msg=f"frame {t}")
    return info


@pytest.mark.parametrize("earlier", [True, False])
def test_abort_sees_the_same_frame_targets_of_earlier_cars(earlier):
    # i: lane 0, just started changing into lane 1 (still 3.5 m off it). j: lane 2, behind a
    # slow car, due for MOBIL, moves to lane 1 in this very frame, 20 m ahead of i.
    # highway-env's loop lets i see j's new target only if j comes first in the list.
    j = (120.0, 8.0, 20.0, 2, 2, 20.0, 1.01)
    i = (100.0, 0.5, 25.0, 0, 1, 25.0, 0.5)
    slow = (135.0, 8.0, 15.0, 2, 2, 15.0, 0.5)
    rows = [j, i, slow] if earlier else [i, j, slow]
    slot_i, slot_j = (2, 1) if earlier else (1, 2)
    info = _compare_hand_scene(rows, frames=20)
    assert bool(info.lane_change[0, slot_j])
    assert bool(info.abort[0, slot_i]) is earlier


def test_multi_car_impacts_keep_the_last_pair():
    # Three cars 0.1 m apart closing at 5 m/s: the middle one is in two "will intersect"
    # pairs in the same frame; highway-env keeps the impact of the later pair (B, C).
    a = (100.0, 4.0, 30.0, 1, 1, 30.0, 0.5)
    b = (105.1, 4.0, 25.0, 1, 1, 25.0, 0.5)
    c = (110.2, 4.0, 20.0, 1, 1, 20.0, 0.5)
    info = _compare_hand_scene([a, b, c], frames=10)
    assert int(np.asarray(info.crash).sum()) == 3


def test_float64_equals_highway_env_with_the_ego_seen_as_a_follower():
    # HighwayConfig(ego_target_speed=...) gives highway-env's ego a target speed; the port
    # reads it from the env and must follow the same traffic, cut-ins ahead of the ego
    # included (seed 7 has one at 25 m/s; the project's scenario uses 30 m/s).
    seen = HighwayConfig(ego_target_speed=30.0)
    env = TrafficAroundEgoEnv(scenario=seen)
    env.reset(seed=7)
    with jax.enable_x64(True):
        scene, road = T.scene_from_env(env)
    assert float(scene.target_speed[0]) == 30.0
    vehicles = list(env.road.vehicles)
    ep = {"initial": _state(vehicles)}
    traj = []
    for action in env_actions():
        env.step(action)
        traj.append(_state(vehicles))
    env.close()
    ep["ref"] = np.stack(traj)
    with jax.enable_x64(True):
        states, info = _run(scene, road)
    np.testing.assert_allclose(states[..., :4], ep["ref"][..., :4], atol=1e-9, rtol=0)
    counts = _check_events(ep, states, info)
    assert counts["lane_change"] >= 1
