"""The paper's highway scenario as a value: :class:`HighwayConfig`.

Plain Python (no highway-env import): the scenario's numbers, its checks, and the
highway-env configuration dict it stands for (:meth:`HighwayConfig.env_config`), which both
:class:`~mpcbuilder.driving.envs.highway_gym.TrafficAroundEgoEnv` (the registered
gymnasium environment) and :class:`~mpcbuilder.driving.envs.highway.HighwayAdapter` build from.

    >>> cfg = HighwayConfig()
    >>> cfg.dt, cfg.n_steps, cfg.env_config()["vehicles_behind"]
    (0.05, 1000, 10)
"""

from __future__ import annotations

import dataclasses
import math

__all__ = ["HighwayConfig"]


@dataclasses.dataclass(frozen=True)
class HighwayConfig:
    """The scenario. Defaults are the paper's (Section V) with the tested notes' choices.

    Attributes:
      lanes: number of lanes (3).
      vehicles_count: other vehicles, those behind the ego included (40).
      n_behind: how many of them spawn behind the ego (10).
      density: highway-env ``vehicles_density``; 2 halves the default spacing (congested).
      duration: episode length [s] (50); the episode is truncated after exactly
        ``round(duration * policy_frequency)`` steps, counted as integers (1000 at 20 Hz).
      discrete: False: continuous (a, delta) at ``control_frequency``; True: the LVLM2PID
        baseline, ``DiscreteMetaAction`` at ``discrete_frequency``.
      control_frequency: continuous-mode policy frequency [Hz] (20 -> dt = 0.05 s).
      simulation_frequency: highway-env integration frequency [Hz] (20). Must be a multiple
        of the policy frequency; keep it equal to ``control_frequency`` for the one-step =
        one-Euler-step property.
      discrete_frequency: discrete-mode policy frequency [Hz] (1).
      target_speeds: discrete-mode target speeds [m/s] (20, 25, 30).
      acceleration_range: [m/s^2] mapped to highway-env's -1..1 (-5, 5).
      steering_range: front-wheel angle [rad] mapped to -1..1 (-pi/4, pi/4).
      out_of_range: what the adapter's
        :meth:`~mpcbuilder.driving.envs.highway.HighwayAdapter.step` does with a control
        outside the ranges: ``"clip"`` (default) clips to the range and sets
        :attr:`~mpcbuilder.driving.envs.highway.StepInfo.clipped`;
        ``"raise"`` raises ValueError. Non-finite controls always raise.
      ego_speed: ego initial speed [m/s] (25).
      ego_spacing: spacing factor between the last car behind and the ego, in highway-env's
        ``create_random`` units; None (default) uses the traffic's own ``1 / density``.
      ego_target_speed: None (default, highway-env as shipped) or a speed [m/s] that the
        NPCs' IDM and MOBIL take as the ego's target speed when they predict how it would
        follow them. A continuous-action ego is a plain ``Vehicle`` with none: IDM then
        divides by ``not_zero(0) = 0.01`` and predicts a braking of order -1e13 m/s^2, so
        MOBIL never finds it safe to cut in ahead of the ego. A discrete-action ego
        (``MDPVehicle``) has its own commanded target speed, which is kept.
      initial_lane: the ego's lane at reset, None for random.
      perception_range: vehicles farther than this (Euclidean, centre to centre) from the
        ego are left out of the observation [m] (200, highway-env's own range).
      offroad_terminal: terminate the episode when the ego's centre leaves the road.
      other_vehicles_type: highway-env class path of the NPCs (IDM + MOBIL).
      seed: base seed: ``reset()`` without a seed uses ``seed + number of earlier resets``.
      render: enable the adapter's :meth:`~mpcbuilder.driving.envs.highway.HighwayAdapter.render`
        (``render_mode="rgb_array"``).
      image_in_observation: attach the BEV frame to every observation (needs ``render``).
      screen_width, screen_height: frame size [px] (800 x 200).
      scaling: pixels per metre (5).
      centering: where the ego sits in the frame, as fractions of (width, height).
      kinematics_vehicles: rows of highway-env's own Kinematics observation (15); the adapter
        does not use it, it is kept as in the notes for anyone reading ``env.unwrapped``.
    """

    lanes: int = 3
    vehicles_count: int = 40
    n_behind: int = 10
    density: float = 2.0
    duration: float = 50.0
    discrete: bool = False
    control_frequency: int = 20
    simulation_frequency: int = 20
    discrete_frequency: int = 1
    target_speeds: tuple[float, ...] = (20.0, 25.0, 30.0)
    acceleration_range: tuple[float, float] = (-5.0, 5.0)
    steering_range: tuple[float, float] = (-math.pi / 4, math.pi / 4)
    out_of_range: str = "clip"
    ego_speed: float = 25.0
    ego_spacing: float | None = None
    ego_target_speed: float | None = None
    initial_lane: int | None = None
    perception_range: float = 200.0
    offroad_terminal: bool = True
    other_vehicles_type: str = "highway_env.vehicle.behavior.IDMVehicle"
    seed: int = 0
    render: bool = False
    image_in_observation: bool = False
    screen_width: int = 800
    screen_height: int = 200
    scaling: float = 5.0
    centering: tuple[float, float] = (0.5, 0.5)
    kinematics_vehicles: int = 15

    def __post_init__(self) -> None:
        if not 0 <= self.n_behind <= self.vehicles_count:
            raise ValueError(f"n_behind={self.n_behind} must be in 0..vehicles_count")
        if self.simulation_frequency % self.policy_frequency:
            # highway-env runs int(sim // policy) frames per step: a non-multiple silently
            # drops time (sim 15 / policy 20 runs zero frames).
            raise ValueError(
                f"simulation_frequency {self.simulation_frequency} must be a multiple of the "
                f"policy frequency {self.policy_frequency}"
            )
        if self.out_of_range not in ("clip", "raise"):
            raise ValueError(f"out_of_range must be 'clip' or 'raise', got {self.out_of_range!r}")
        if self.image_in_observation and not self.render:
            raise ValueError("image_in_observation needs render=True")
        if self.ego_target_speed is not None and not (
            math.isfinite(self.ego_target_speed) and self.ego_target_speed > 0
        ):
            raise ValueError(f"ego_target_speed must be > 0 m/s, got {self.ego_target_speed!r}")
        if self.initial_lane is not None and not 0 <= self.initial_lane < self.lanes:
            raise ValueError(f"initial_lane {self.initial_lane} is not a lane")
        for name in ("acceleration_range", "steering_range"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name} must be (low, high) with low < high")

    @property
    def policy_frequency(self) -> int:
        """Steps per second of the active mode [Hz]."""
        return self.discrete_frequency if self.discrete else self.control_frequency

    @property
    def dt(self) -> float:
        """Time per policy step [s] (0.05 continuous, 1.0 discrete)."""
        return 1.0 / self.policy_frequency

    @property
    def n_steps(self) -> int:
        """Policy steps per episode (1000 continuous, 50 discrete for 50 s)."""
        return round(self.duration * self.policy_frequency)

    def env_config(self) -> dict:
        """The highway-env configuration dict this scenario stands for."""
        if self.discrete:
            action = {"type": "DiscreteMetaAction", "target_speeds": list(self.target_speeds)}
        else:
            action = {
                "type": "ContinuousAction",
                "longitudinal": True,
                "lateral": True,
                "acceleration_range": list(self.acceleration_range),
                "steering_range": list(self.steering_range),
                "clip": True,
            }
        return {
            "lanes_count": self.lanes,
            "vehicles_count": self.vehicles_count,
            "vehicles_density": self.density,
            # TrafficAroundEgoEnv truncates after round(duration * policy) steps, counted as
            # integers (highway-env's own test sums 1/policy as floats: 1001 steps for 50 s).
            "duration": self.duration,
            "simulation_frequency": self.simulation_frequency,
            "policy_frequency": self.policy_frequency,
            "action": action,
            "observation": {
                "type": "Kinematics",
                "vehicles_count": self.kinematics_vehicles,
                "features": ["presence", "x", "y", "vx", "vy", "heading"],
                "absolute": True,
                "normalize": False,
                "clip": False,
                "see_behind": True,
                "order": "sorted",
            },
            "offroad_terminal": self.offroad_terminal,
            "other_vehicles_type": self.other_vehicles_type,
            "initial_lane_id": self.initial_lane,
            "screen_width": self.screen_width,
            "screen_height": self.screen_height,
            "scaling": self.scaling,
            "centering_position": list(self.centering),
            # Keys of TrafficAroundEgoEnv.
            "vehicles_behind": self.n_behind,
            "ego_speed": self.ego_speed,
            "ego_spacing": self.ego_spacing if self.ego_spacing is not None else 1 / self.density,
            "ego_target_speed": self.ego_target_speed,
        }
