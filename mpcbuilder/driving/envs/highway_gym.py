"""The paper's congested highway as a registered gymnasium environment.

:data:`~mpcbuilder.driving.envs.registration.ENV_ID` (``"mpcbuilder/highway-congested-v0"``)
is registered with gymnasium when :mod:`mpcbuilder.driving.envs` is imported (see
:mod:`~mpcbuilder.driving.envs.registration`). Import it first, or let gymnasium import it
through the ``module:id`` form::

    import gymnasium
    import mpcbuilder.driving.envs  # registers the id

    env = gymnasium.make("mpcbuilder/highway-congested-v0", render_mode="rgb_array")
    env = gymnasium.make("mpcbuilder.driving.envs:mpcbuilder/highway-congested-v0")

The environment is :class:`TrafficAroundEgoEnv`: highway-env's ``highway-v0`` configured
from a :class:`~mpcbuilder.driving.envs.highway_config.HighwayConfig` (the paper's by
default; pass ``scenario=HighwayConfig(...)`` for another, and ``config={...}`` for raw
highway-env keys on top, merged shallowly as highway-env does). Its spaces are
highway-env's: a ``[-1, 1]^2`` ``Box`` action (acceleration, steering) and the absolute,
unnormalised Kinematics observation (15 rows of presence, x, y, vx, vy, heading). A seed
gives exactly the scene and traffic of :meth:`~mpcbuilder.driving.envs.highway.HighwayAdapter.reset`
with that seed, and the same actions give the same trajectory (the adapter drives this
very class; ``tests/test_highway_gym.py`` checks both, and ``check_env``).

Private highway-env hooks that remain, and why (they tie the project to highway-env's
internals, hence the ``highway-env<1.13`` pin):

- ``_create_vehicles``: highway-env spawns every car ahead of the frontmost one and the ego
  first, so nothing follows the ego at t = 0; the paper's scenario needs ``vehicles_behind``
  NPCs spawned before the ego. highway-env offers no public spawn hook, and reordering the
  draws any other way would change every seed's scene.
- ``_is_truncated``: highway-env compares a float sum of ``1/policy_frequency`` with the
  duration (50 s at 20 Hz truncates after 1001 steps); here it is an integer step count,
  so a gymnasium episode is exactly ``HighwayConfig.n_steps`` long. (highway-env's docs
  name ``_reset``/``_reward``/``_is_terminated``/``_is_truncated`` as the overrides of a
  custom environment; this one is of that kind.)
- ``_automatic_rendering``: highway-env renders the intermediate simulation frames of a
  multi-frame step (the 1 Hz discrete mode) through it; the override collects them into
  :attr:`TrafficAroundEgoEnv.frame_sink` on request and otherwise skips them.

``render`` and ``default_config`` are public overrides (the ego drawn green, red once
crashed; the extra config keys).
"""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.envs.highway_env import HighwayEnv
from highway_env.vehicle.graphics import VehicleGraphics
from highway_env.vehicle.kinematics import Vehicle

from mpcbuilder.driving.envs.highway_config import HighwayConfig

__all__ = ["CRASH_COLOR", "EGO_COLOR", "TrafficAroundEgoEnv"]

#: Colour of the ego in both modes (highway-env draws a continuous-action ego yellow).
EGO_COLOR = VehicleGraphics.GREEN
CRASH_COLOR = VehicleGraphics.RED


class TrafficAroundEgoEnv(HighwayEnv):
    """``highway-v0`` with ``vehicles_behind`` NPCs spawned behind the ego.

    highway-env's ``Vehicle.create_random`` always places a new car ahead of the frontmost
    one; the stock env creates the ego first, so nobody follows it. Here the first
    ``vehicles_behind`` NPCs are created before the ego, the ego next (``ego_spacing`` ahead
    of them), then the rest ahead. All randomness still goes through ``road.np_random``, so a
    seed fixes the scene. The ego is ``road.vehicles[0]`` as in the stock env. ``render``
    colours the ego green (red once crashed) whatever its class.

    Args:
      config: highway-env configuration keys, applied over ``scenario.env_config()``.
      render_mode: gymnasium's: None, ``"rgb_array"`` or ``"human"``.
      scenario: the scenario; None is the paper's (``HighwayConfig()``). Only its
        environment part is used (``render`` and ``image_in_observation`` are the
        adapter's; pass ``render_mode`` here).

    Attributes:
      scenario: the scenario the configuration was built from.
      frame_sink: when a list, intermediate simulation frames are appended to it.
    """

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update(
            {"vehicles_behind": 0, "ego_speed": 25.0, "ego_spacing": 1.0, "ego_target_speed": None}
        )
        return config

    def __init__(
        self,
        config: dict | None = None,
        render_mode: str | None = None,
        scenario: HighwayConfig | None = None,
    ) -> None:
        self.scenario = scenario if scenario is not None else HighwayConfig()
        self.frame_sink: list[np.ndarray] | None = None
        merged = {**self.scenario.env_config(), **(config or {})}
        super().__init__(config=merged, render_mode=render_mode)

    @property
    def policy_frames(self) -> int:
        """Simulation frames per policy step."""
        return int(self.config["simulation_frequency"] // self.config["policy_frequency"])

    @property
    def max_policy_steps(self) -> int:
        """Policy steps per episode: ``round(duration * policy_frequency)``."""
        return round(self.config["duration"] * self.config["policy_frequency"])

    def _create_vehicles(self) -> None:
        npc_type = utils.class_from_path(self.config["other_vehicles_type"])
        spacing = 1 / self.config["vehicles_density"]
        n_behind = self.config["vehicles_behind"]

        def spawn_npc() -> None:
            npc = npc_type.create_random(self.road, spacing=spacing)
            npc.randomize_behavior()
            self.road.vehicles.append(npc)

        for _ in range(n_behind):
            spawn_npc()
        base = Vehicle.create_random(
            self.road,
            speed=self.config["ego_speed"],
            lane_id=self.config["initial_lane_id"],
            spacing=self.config["ego_spacing"],
        )
        ego = self.action_type.vehicle_class(self.road, base.position, base.heading, base.speed)
        seen_as = self.config.get("ego_target_speed")
        if seen_as is not None and not hasattr(ego, "target_speed"):
            # what IDM's getattr(ego, "target_speed", 0) reads when an NPC's MOBIL asks how
            # the ego would brake behind it (see HighwayConfig.ego_target_speed)
            ego.target_speed = float(seen_as)
        self.controlled_vehicles = [ego]
        self.road.vehicles.insert(0, ego)
        for _ in range(self.config["vehicles_count"] - n_behind):
            spawn_npc()

    def _is_truncated(self) -> bool:
        # self.steps counts simulation frames from reset (integers, no float drift).
        return self.steps >= self.max_policy_steps * self.policy_frames

    def render(self) -> np.ndarray | None:
        if self.vehicle is not None:
            self.vehicle.color = CRASH_COLOR if self.vehicle.crashed else EGO_COLOR
        return super().render()

    def _automatic_rendering(self) -> None:
        # Intermediate simulation frames of a multi-frame step (discrete mode), on request.
        if self.frame_sink is not None and self.render_mode == "rgb_array":
            self.frame_sink.append(self.render())
