"""highway-env adapter: the paper's congested three-lane scenario behind a small interface.

:class:`HighwayAdapter` wraps highway-env's ``highway-v0`` (highway-env 1.12, gymnasium 1.x)
and speaks mpcbuilder's vocabulary: it returns :class:`~mpcbuilder.driving.scene.Observation` values
built from ground truth (``env.unwrapped``), takes the control ``u = (a, delta)`` in SI units
and maps it to highway-env's ``[-1, 1]`` action box, and reports crash / off-road / time in a
:class:`StepInfo`. Two modes:

- continuous (the MPC methods): ``ContinuousAction`` (acceleration + front-wheel steering),
  simulation 20 Hz = policy 20 Hz, so one :meth:`HighwayAdapter.step` is one Euler step of
  :class:`~mpcbuilder.primitives.bicycle.KinematicBicycle` with ``dt = 0.05`` s;
- discrete (the LVLM2PID baseline): ``DiscreteMetaAction`` with target speeds 20/25/30 m/s at
  1 Hz, driven by :meth:`HighwayAdapter.step_command` with a
  :class:`~mpcbuilder.driving.commands.Command`.

highway-env spawns every vehicle ahead of the previous one and the ego first, so nothing is
behind the ego at t = 0. The environment class here spawns ``n_behind`` NPCs before the ego.

The env is constructed directly (no gymnasium registration, no global side effects):

    >>> adapter = HighwayAdapter(HighwayConfig(vehicles_count=10, n_behind=3))
    >>> obs = adapter.reset(seed=0)
    >>> obs, info = adapter.step(0.0, 0.0)
    >>> info.time, info.crashed
    (0.05, False)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from highway_env import utils
from highway_env.envs.highway_env import HighwayEnv
from highway_env.vehicle.graphics import VehicleGraphics
from highway_env.vehicle.kinematics import Vehicle

from mpcbuilder.driving.commands import PID_COMMANDS, Command
from mpcbuilder.driving.envs.gaps import LaneGaps, lane_gaps
from mpcbuilder.driving.scene import Observation

__all__ = ["HighwayAdapter", "HighwayConfig", "PixelTransform", "StepInfo", "TrafficAroundEgoEnv"]

#: Colour of the ego in both modes (highway-env draws a continuous-action ego yellow).
EGO_COLOR = VehicleGraphics.GREEN
CRASH_COLOR = VehicleGraphics.RED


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
      out_of_range: what :meth:`HighwayAdapter.step` does with a control outside the ranges:
        ``"clip"`` (default) clips to the range and sets :attr:`StepInfo.clipped`;
        ``"raise"`` raises ValueError. Non-finite controls always raise.
      ego_speed: ego initial speed [m/s] (25).
      ego_spacing: spacing factor between the last car behind and the ego, in highway-env's
        ``create_random`` units; None (default) uses the traffic's own ``1 / density``.
      initial_lane: the ego's lane at reset, None for random.
      perception_range: vehicles farther than this (Euclidean, centre to centre) from the
        ego are left out of the observation [m] (200, highway-env's own range).
      offroad_terminal: terminate the episode when the ego's centre leaves the road.
      other_vehicles_type: highway-env class path of the NPCs (IDM + MOBIL).
      seed: base seed: ``reset()`` without a seed uses ``seed + number of earlier resets``.
      render: enable :meth:`HighwayAdapter.render` (``render_mode="rgb_array"``).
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
        """Time per :meth:`HighwayAdapter.step` [s] (0.05 continuous, 1.0 discrete)."""
        return 1.0 / self.policy_frequency

    @property
    def n_steps(self) -> int:
        """Steps per episode (1000 continuous, 50 discrete for 50 s)."""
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
            # highway-env truncates on a float sum of 1/policy that falls short of 50 after
            # 1000 steps; the adapter counts steps itself, this only keeps it out of the way.
            "duration": self.duration + 2 * self.dt,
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
        }


class TrafficAroundEgoEnv(HighwayEnv):
    """``highway-v0`` with ``vehicles_behind`` NPCs spawned behind the ego.

    highway-env's ``Vehicle.create_random`` always places a new car ahead of the frontmost
    one; the stock env creates the ego first, so nobody follows it. Here the first
    ``vehicles_behind`` NPCs are created before the ego, the ego next (``ego_spacing`` ahead
    of them), then the rest ahead. All randomness still goes through ``road.np_random``, so a
    seed fixes the scene. The ego is ``road.vehicles[0]`` as in the stock env. ``render``
    colours the ego green (red once crashed) whatever its class.
    """

    @classmethod
    def default_config(cls) -> dict:
        config = super().default_config()
        config.update({"vehicles_behind": 0, "ego_speed": 25.0})
        return config

    def __init__(self, config: dict | None = None, render_mode: str | None = None) -> None:
        self.frame_sink: list[np.ndarray] | None = None
        super().__init__(config=config, render_mode=render_mode)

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
        self.controlled_vehicles = [ego]
        self.road.vehicles.insert(0, ego)
        for _ in range(self.config["vehicles_count"] - n_behind):
            spawn_npc()

    def render(self) -> np.ndarray | None:
        if self.vehicle is not None:
            self.vehicle.color = CRASH_COLOR if self.vehicle.crashed else EGO_COLOR
        return super().render()

    def _automatic_rendering(self) -> None:
        # Intermediate simulation frames of a multi-frame step (discrete mode), on request.
        if self.frame_sink is not None and self.render_mode == "rgb_array":
            self.frame_sink.append(self.render())


@dataclasses.dataclass(frozen=True)
class StepInfo:
    """What happened in one step.

    Attributes:
      time: simulation time after the step [s] (``step * dt``, no float drift).
      step: steps taken in this episode.
      crashed: the ego collided (highway-env's rectangle test).
      offroad: the ego's centre is off the road.
      terminated: crashed, or off-road with ``offroad_terminal``.
      truncated: the episode reached ``n_steps``.
      clipped: the commanded control was outside the ranges and was clipped.
      applied: ``(a, delta)`` highway-env actually applied in the last simulation frame
        (after clipping and its own overrides: a crashed car brakes with ``a = -v``).
      frames: intermediate BEV frames of a multi-frame step when requested, else empty.
    """

    time: float
    step: int
    crashed: bool
    offroad: bool
    terminated: bool
    truncated: bool
    clipped: bool = False
    applied: tuple[float, float] = (math.nan, math.nan)
    frames: tuple[np.ndarray, ...] = ()

    @property
    def done(self) -> bool:
        """The episode is over (terminated or truncated)."""
        return self.terminated or self.truncated


@dataclasses.dataclass(frozen=True)
class PixelTransform:
    """World metres -> frame pixels for a frame rendered with the ego at ``center``.

    ``pixel = (world - origin) * scaling`` with ``origin = center - centering * size /
    scaling``: column from x, row from y (both increase right / down; lane 0 is at the top).
    highway-env truncates to integers when drawing; this returns floats (< 1 px apart).

    Attributes:
      center: world ``(x, y)`` the frame is centred on (the ego's position at render time).
      scaling: pixels per metre.
      width, height: frame size [px].
      centering: fractions of (width, height) where ``center`` is drawn.

    Example:
      >>> tf = PixelTransform(center=(100.0, 4.0), scaling=5.0, width=800, height=200)
      >>> tf([[100.0, 4.0], [110.0, 8.0]]).tolist()
      [[400.0, 100.0], [450.0, 120.0]]
    """

    center: tuple[float, float]
    scaling: float
    width: int
    height: int
    centering: tuple[float, float] = (0.5, 0.5)

    @property
    def origin(self) -> np.ndarray:
        """World ``(x, y)`` of pixel ``(0, 0)``."""
        size = np.array([self.width, self.height], dtype=np.float64)
        return (
            np.asarray(self.center, np.float64) - np.asarray(self.centering) * size / self.scaling
        )

    def __call__(self, xy: Sequence | np.ndarray) -> np.ndarray:
        """Map ``(..., 2)`` world points to ``(..., 2)`` pixel ``(column, row)`` floats."""
        return (np.asarray(xy, dtype=np.float64) - self.origin) * self.scaling

    def inverse(self, px: Sequence | np.ndarray) -> np.ndarray:
        """Map ``(..., 2)`` pixel ``(column, row)`` back to world ``(x, y)``."""
        return np.asarray(px, dtype=np.float64) / self.scaling + self.origin


class HighwayAdapter:
    """The paper's highway scenario with mpcbuilder's observation and control types.

    Args:
      config: the scenario (defaults: the paper's).

    Attributes:
      config: the scenario.
      seed: the seed of the current episode.
    """

    def __init__(self, config: HighwayConfig | None = None) -> None:
        self.config = config if config is not None else HighwayConfig()
        self._env = TrafficAroundEgoEnv(
            config=self.config.env_config(),
            render_mode="rgb_array" if self.config.render else None,
        )
        self._episodes = 0
        self._steps = 0
        self._done = True
        self.seed: int | None = None

    # -- episode ---------------------------------------------------------------------------

    @property
    def unwrapped(self) -> TrafficAroundEgoEnv:
        """The highway-env environment (ground truth: ``.vehicle``, ``.road``, ``.time``)."""
        return self._env

    @property
    def dt(self) -> float:
        """Time per step [s]."""
        return self.config.dt

    @property
    def n_steps(self) -> int:
        """Steps per episode."""
        return self.config.n_steps

    @property
    def steps(self) -> int:
        """Steps taken in the current episode."""
        return self._steps

    @property
    def time(self) -> float:
        """Simulation time of the current episode [s]."""
        return self._steps / self.config.policy_frequency

    @property
    def done(self) -> bool:
        """The current episode is over (or none was started)."""
        return self._done

    def reset(self, seed: int | None = None) -> Observation:
        """Start an episode.

        Args:
          seed: scene seed; None uses ``config.seed + number of earlier resets``. The same
            seed gives the same scene and, for the same controls, the same evolution.

        Returns:
          The initial observation.
        """
        self.seed = self.config.seed + self._episodes if seed is None else int(seed)
        self._episodes += 1
        self._env.reset(seed=self.seed)
        self._steps = 0
        self._done = False
        return self.observe()

    def close(self) -> None:
        """Release the renderer."""
        self._env.close()

    def __enter__(self) -> HighwayAdapter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- control ---------------------------------------------------------------------------

    def to_env_action(self, a: float, delta: float) -> tuple[np.ndarray, bool]:
        """Map ``(a, delta)`` in SI units to highway-env's ``[-1, 1]^2`` action.

        Linear maps of ``acceleration_range`` and ``steering_range`` onto [-1, 1] (the inverse
        of highway-env's ``utils.lmap``): ``(a / 5, delta / (pi / 4))`` with the defaults.

        Args:
          a: acceleration [m/s^2].
          delta: front-wheel steering angle [rad], positive to the right (towards lane 2).

        Returns:
          The normalised action and whether it had to be clipped.

        Raises:
          ValueError: for non-finite input, or out-of-range input with ``out_of_range="raise"``.

        Example:
          >>> adapter = HighwayAdapter(HighwayConfig(vehicles_count=5, n_behind=1))
          >>> action, clipped = adapter.to_env_action(2.5, math.pi / 8)
          >>> action.tolist(), clipped
          ([0.5, 0.5], False)
        """
        u = np.array([a, delta], dtype=np.float64)
        if not np.all(np.isfinite(u)):
            raise ValueError(f"control must be finite, got a={a}, delta={delta}")
        lo = np.array([self.config.acceleration_range[0], self.config.steering_range[0]])
        hi = np.array([self.config.acceleration_range[1], self.config.steering_range[1]])
        clipped = bool(np.any(u < lo) or np.any(u > hi))
        if clipped:
            if self.config.out_of_range == "raise":
                raise ValueError(
                    f"control (a={a}, delta={delta}) out of range: a must be in "
                    f"[{lo[0]}, {hi[0]}] m/s^2 and delta in [{lo[1]:.4f}, {hi[1]:.4f}] rad"
                )
            u = np.clip(u, lo, hi)
        return 2.0 * (u - lo) / (hi - lo) - 1.0, clipped

    def step(self, a: float, delta: float) -> tuple[Observation, StepInfo]:
        """Apply ``u = (a, delta)`` for one control period (continuous mode).

        Args:
          a: acceleration [m/s^2].
          delta: front-wheel steering angle [rad].

        Returns:
          The new observation and what happened.

        Raises:
          RuntimeError: in discrete mode, or if the episode is over (stop at ``info.done``:
            highway-env would keep simulating a crashed car).
          ValueError: see :meth:`to_env_action`.
        """
        if self.config.discrete:
            raise RuntimeError("discrete mode: use step_command(command)")
        action, clipped = self.to_env_action(a, delta)
        return self._advance(action, clipped, record_frames=False)

    def step_command(
        self, command: Command, record_frames: bool = False
    ) -> tuple[Observation, StepInfo]:
        """Apply a meta-action for one policy period (discrete mode, 1 s by default).

        highway-env's ``MDPVehicle`` controller executes it: lane changes move its target lane
        by one (silently ignored at the road edge, no gap check), FASTER / SLOWER step the
        target speed through ``target_speeds``, IDLE keeps both.

        Args:
          command: one of :data:`~mpcbuilder.driving.commands.PID_COMMANDS`.
          record_frames: also return the intermediate simulation frames (needs ``render``) in
            :attr:`StepInfo.frames`; the last frame is :meth:`render`'s after the step.

        Returns:
          The new observation and what happened.
        """
        if not self.config.discrete:
            raise RuntimeError("continuous mode: use step(a, delta)")
        command = Command(command)
        if command not in PID_COMMANDS:
            raise ValueError(f"unknown command {command}")
        if record_frames and not self.config.render:
            raise RuntimeError("record_frames needs HighwayConfig(render=True)")
        action = self._env.action_type.actions_indexes[command.value]
        return self._advance(action, False, record_frames)

    def _advance(
        self, action: np.ndarray | int, clipped: bool, record_frames: bool
    ) -> tuple[Observation, StepInfo]:
        if self._done:
            raise RuntimeError("the episode is over (or was never started): call reset()")
        self._env.frame_sink = [] if record_frames else None
        try:
            _, _, terminated, _, _ = self._env.step(action)
        finally:
            frames, self._env.frame_sink = self._env.frame_sink, None
        self._steps += 1
        ego = self._env.vehicle
        truncated = self._steps >= self.n_steps
        self._done = bool(terminated or truncated)
        info = StepInfo(
            time=self.time,
            step=self._steps,
            crashed=bool(ego.crashed),
            offroad=not ego.on_road,
            terminated=bool(terminated),
            truncated=bool(truncated and not terminated),
            clipped=clipped,
            applied=(float(ego.action["acceleration"]), float(ego.action["steering"])),
            frames=tuple(frames or ()),
        )
        return self.observe(), info

    def available_commands(self) -> tuple[Command, ...]:
        """Commands highway-env offers now (discrete mode; no lane change off the road)."""
        if not self.config.discrete:
            raise RuntimeError("available_commands is for the discrete mode")
        names = self._env.action_type.actions
        return tuple(Command(names[i]) for i in self._env.get_available_actions())

    # -- perception ------------------------------------------------------------------------

    def observe(self, image: bool | None = None) -> Observation:
        """The current ground-truth observation.

        The ego is ``(x, y, heading, speed)`` (heading not wrapped). Other vehicles within
        ``perception_range`` (crashed ones included: they are obstacles) are ``(x, y, vx,
        vy)``, nearest first by ``|x - x_ego|``. ``(vx, vy) = speed * (cos, sin)(heading +
        beta)`` with ``beta = arctan(tan(steering) / 2)`` and the steering each car applied
        in the last simulation frame: the position derivative of highway-env's kinematics
        (its Kinematics observation leaves ``beta`` out, which understates a lane-changing
        car's lateral speed by about ``speed * beta``).

        Args:
          image: attach the BEV frame; None follows ``config.image_in_observation``.

        Returns:
          The observation.
        """
        env = self._env
        ego = env.vehicle
        others = [v for v in env.road.vehicles if v is not ego]
        if others:
            pos = np.array([v.position for v in others], dtype=np.float64)
            speed = np.array([v.speed for v in others], dtype=np.float64)
            heading = np.array([v.heading for v in others], dtype=np.float64)
            steer = np.array([v.action.get("steering", 0.0) for v in others], np.float64)
            course = heading + np.arctan(0.5 * np.tan(steer))
            rel = pos - ego.position
            keep = np.hypot(rel[:, 0], rel[:, 1]) <= self.config.perception_range
            rows = np.column_stack([pos, speed * np.cos(course), speed * np.sin(course)])[keep]
            rows = rows[np.argsort(np.abs(rel[keep, 0]), kind="stable")]
        else:
            rows = np.zeros((0, 4))
        lanes = env.road.network.graph["0"]["1"]
        want_image = self.config.image_in_observation if image is None else image
        return Observation(
            time=self.time,
            ego=np.array([ego.position[0], ego.position[1], ego.heading, ego.speed]),
            vehicles=rows,
            lane_centers=np.array([lane.position(0.0, 0.0)[1] for lane in lanes]),
            lane_width=float(lanes[0].width_at(0.0)),
            image=self.render() if want_image else None,
        )

    def lane_gaps(self, lane: int) -> LaneGaps:
        """Ground-truth bumper gaps and TTC in ``lane`` (:func:`~.gaps.lane_gaps`)."""
        return lane_gaps(self.observe(image=False), lane)

    # -- rendering -------------------------------------------------------------------------

    def render(self) -> np.ndarray:
        """The bird's-eye view, ``(screen_height, screen_width, 3)`` uint8, ego centred, green.

        Raises:
          RuntimeError: if the adapter was built without ``render=True``.
        """
        if not self.config.render:
            raise RuntimeError("rendering is off: construct with HighwayConfig(render=True)")
        return self._env.render()

    def pixel_transform(self) -> PixelTransform:
        """World -> pixel map of the frame :meth:`render` draws now (centred on the ego).

        Take it together with the frame: after the next step the ego has moved.
        """
        return PixelTransform(
            center=(float(self._env.vehicle.position[0]), float(self._env.vehicle.position[1])),
            scaling=self.config.scaling,
            width=self.config.screen_width,
            height=self.config.screen_height,
            centering=tuple(self.config.centering),
        )
