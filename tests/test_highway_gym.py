"""The paper's scenario as a registered gymnasium environment (issue 15, item 6).

``mpcbuilder/highway-congested-v0`` passes gymnasium's own ``check_env`` and, for a seed
and the same actions, gives exactly the scene and trajectory of the
:class:`~mpcbuilder.driving.envs.HighwayAdapter` path the experiments use.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
pytest.importorskip("highway_env")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from mpcbuilder.driving.envs import ENV_ID, HighwayAdapter, HighwayConfig  # noqa: E402
from mpcbuilder.driving.envs.highway_gym import TrafficAroundEgoEnv  # noqa: E402

SMALL = HighwayConfig(vehicles_count=12, n_behind=4)


def _states(env) -> np.ndarray:
    return np.array([[*v.position, v.heading, v.speed] for v in env.road.vehicles])


def test_the_id_is_registered_on_import_and_makes_the_scenario():
    spec = gymnasium.spec(ENV_ID)
    assert spec.entry_point == "mpcbuilder.driving.envs.highway_gym:TrafficAroundEgoEnv"
    env = gymnasium.make(ENV_ID)
    try:
        base = env.unwrapped
        assert isinstance(base, TrafficAroundEgoEnv)
        assert base.scenario == HighwayConfig()
        assert len(base.road.vehicles) == 1 + 40 and base.config["vehicles_behind"] == 10
        assert env.action_space.shape == (2,) and env.observation_space.shape == (15, 6)
    finally:
        env.close()


def test_the_module_id_form_imports_the_package_itself():
    env = gymnasium.make(f"mpcbuilder.driving.envs:{ENV_ID}", scenario=SMALL)
    assert len(env.unwrapped.road.vehicles) == 13
    env.close()


def test_scenario_and_raw_config_keys():
    env = gymnasium.make(ENV_ID, scenario=SMALL, config={"lanes_count": 4})
    base = env.unwrapped
    assert base.scenario is SMALL and base.config["lanes_count"] == 4
    assert len(base.road.network.graph["0"]["1"]) == 4
    env.close()


def test_check_env_passes():
    env = gymnasium.make(ENV_ID, scenario=SMALL, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)  # raises on a failed check; spec set: render modes too
    # The only complaints: highway-env's unbounded Kinematics box (absolute coordinates).
    messages = [str(w.message) for w in caught]
    assert all("infinity" in m for m in messages), messages
    env.close()


@pytest.mark.parametrize("seed", [0, 11])
def test_same_scene_and_trajectory_as_the_adapter(seed):
    rng = np.random.default_rng(seed)
    controls = np.column_stack([rng.uniform(-4, 4, 60), rng.uniform(-0.05, 0.05, 60)])
    env = gymnasium.make(ENV_ID)  # the paper's scenario, as the adapter's default
    adapter = HighwayAdapter()
    try:
        obs, _ = env.reset(seed=seed)
        adapter.reset(seed)
        np.testing.assert_array_equal(_states(env.unwrapped), _states(adapter.unwrapped))
        np.testing.assert_array_equal(obs, adapter.unwrapped.observation_type.observe())
        for a, delta in controls:
            action, _ = adapter.to_env_action(a, delta)  # float64, as the adapter sends it
            obs, _, terminated, truncated, _ = env.step(action)
            _, info = adapter.step(a, delta)
            np.testing.assert_array_equal(_states(env.unwrapped), _states(adapter.unwrapped))
            np.testing.assert_array_equal(obs, adapter.unwrapped.observation_type.observe())
            assert (terminated, truncated) == (info.terminated, info.truncated)
            if info.done:
                break
    finally:
        env.close()
        adapter.close()


@pytest.mark.parametrize("discrete", [False, True])
def test_an_episode_is_exactly_n_steps(discrete):
    scenario = HighwayConfig(vehicles_count=0, n_behind=0, duration=3.0, discrete=discrete)
    env = gymnasium.make(ENV_ID, scenario=scenario)
    env.reset(seed=0)

    def action():  # IDLE / no input, on an empty road
        return 1 if discrete else np.zeros(2, np.float32)

    flags = [env.step(action())[2:4] for _ in range(scenario.n_steps)]
    assert flags == [(False, False)] * (scenario.n_steps - 1) + [(False, True)]
    env.close()
