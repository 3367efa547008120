"""highway-env adapter: the paper's congested three-lane scenario behind a small interface.

:class:`HighwayAdapter` drives :class:`~mpcbuilder.driving.envs.highway_gym.TrafficAroundEgoEnv`
(highway-env's ``highway-v0`` with traffic behind the ego; the gymnasium environment
registered as ``"mpcbuilder/highway-congested-v0"``, highway-env 1.12, gymnasium 1.x) and
speaks mpcbuilder's vocabulary: it returns :class:`~mpcbuilder.driving.scene.Observation`
values built from ground truth (``env.unwrapped``), takes the control ``u = (a, delta)`` in
SI units and maps it to highway-env's ``[-1, 1]`` action box, and reports crash / off-road /
time in a :class:`StepInfo`. Two modes:

- continuous (the MPC methods): ``ContinuousAction`` (acceleration + front-wheel steering),
  simulation 20 Hz = policy 20 Hz, so one :meth:`HighwayAdapter.step` is one Euler step of
  :class:`~mpcbuilder.primitives.bicycle.KinematicBicycle` with ``dt = 0.05`` s;
- discrete (the LVLM2PID baseline): ``DiscreteMetaAction`` with target speeds 20/25/30 m/s at
  1 Hz, driven by :meth:`HighwayAdapter.step_command` with a
  :class:`~mpcbuilder.driving.commands.Command`.

The pieces live by concept: the scenario in :mod:`~mpcbuilder.driving.envs.highway_config`
(:class:`HighwayConfig`), the gymnasium environment and its remaining private highway-env
hooks in :mod:`~mpcbuilder.driving.envs.highway_gym`, the world-to-pixel map in
:mod:`~mpcbuilder.driving.envs.pixels` (:class:`PixelTransform`); this module re-exports
them. The adapter builds its env directly (no gymnasium wrappers, no registry lookup):

    >>> adapter = HighwayAdapter(HighwayConfig(vehicles_count=10, n_behind=3))
    >>> obs = adapter.reset(seed=0)
    >>> obs, info = adapter.step(0.0, 0.0)
    >>> info.time, info.crashed
    (0.05, False)
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mpcbuilder.driving.commands import PID_COMMANDS, Command
from mpcbuilder.driving.envs.gaps import LaneGaps, lane_gaps
from mpcbuilder.driving.envs.highway_config import HighwayConfig
from mpcbuilder.driving.envs.highway_gym import TrafficAroundEgoEnv
from mpcbuilder.driving.envs.pixels import PixelTransform
from mpcbuilder.driving.scene import Observation

__all__ = ["HighwayAdapter", "HighwayConfig", "PixelTransform", "StepInfo", "TrafficAroundEgoEnv"]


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
        # The registered gymnasium environment's class, built directly (no wrappers: the
        # adapter reads ground truth and counts its own steps).
        self._env = TrafficAroundEgoEnv(
            scenario=self.config,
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
        vy)``, nearest first by ``|x - x_ego|``, with the acceleration each applied in the
        last simulation frame (``accelerations``). ``(vx, vy) = speed * (cos, sin)(heading +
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
            accel = np.array([v.action.get("acceleration", 0.0) for v in others], np.float64)
            course = heading + np.arctan(0.5 * np.tan(steer))
            rel = pos - ego.position
            keep = np.hypot(rel[:, 0], rel[:, 1]) <= self.config.perception_range
            rows = np.column_stack([pos, speed * np.cos(course), speed * np.sin(course)])[keep]
            order = np.argsort(np.abs(rel[keep, 0]), kind="stable")
            rows, accel = rows[order], accel[keep][order]
        else:
            rows, accel = np.zeros((0, 4)), np.zeros(0)
        lanes = env.road.network.graph["0"]["1"]
        want_image = self.config.image_in_observation if image is None else image
        return Observation(
            time=self.time,
            ego=np.array([ego.position[0], ego.position[1], ego.heading, ego.speed]),
            vehicles=rows,
            lane_centers=np.array([lane.position(0.0, 0.0)[1] for lane in lanes]),
            lane_width=float(lanes[0].width_at(0.0)),
            image=self.render() if want_image else None,
            accelerations=accel,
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
