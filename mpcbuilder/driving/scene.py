"""What the controller and the planner observe: the ego, the lanes and the other vehicles.

Plain NumPy on the host: an :class:`Observation` is made once per control step by an
environment adapter (e.g. :mod:`mpcbuilder.driving.envs.highway`) and turned into primitive
numbers by the Primitive Assigner. Coordinates follow highway-env: x forward, y to the
right (towards higher lane indices), heading positive to the right, SI units.
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: Length and width of highway-env's vehicles [m].
VEHICLE_LENGTH, VEHICLE_WIDTH = 5.0, 2.0


@dataclasses.dataclass(frozen=True)
class Observation:
    """One snapshot of the scene.

    Attributes:
      time: simulation time [s].
      ego: ``(x, y, theta, v)`` of the ego vehicle.
      vehicles: ``(M, 4)`` array of ``(x, y, vx, vy)`` for the M other vehicles perceived
        (M varies from step to step).
      lane_centers: y of each lane centre [m], lane 0 first (the leftmost).
      lane_width: lane width [m].
      image: optional bird's-eye-view RGB frame ``(H, W, 3)`` uint8 for a vision planner.
      accelerations: optional ``(M,)`` longitudinal acceleration of each row of
        :attr:`vehicles` [m/s^2] (highway-env: the action each car applied in the last
        frame); None where the source does not measure it.

    Raises:
      ValueError: a field has the wrong shape, or a number is NaN or infinite (naming
        the field and the entry): a controller must not plan from a broken measurement.
    """

    time: float
    ego: np.ndarray
    vehicles: np.ndarray
    lane_centers: np.ndarray
    lane_width: float = 4.0
    image: np.ndarray | None = None
    accelerations: np.ndarray | None = None

    def __post_init__(self) -> None:
        ego = np.asarray(self.ego, dtype=np.float64).reshape(-1)
        if ego.shape != (4,):
            raise ValueError(f"ego must be (x, y, theta, v), got shape {ego.shape}")
        veh = np.asarray(self.vehicles, dtype=np.float64).reshape(-1, 4)
        lanes = np.asarray(self.lane_centers, dtype=np.float64).reshape(-1)
        if lanes.size == 0:
            raise ValueError("an observation needs at least one lane")
        accel = self.accelerations
        if accel is not None:
            accel = np.asarray(accel, dtype=np.float64)
            if accel.shape != (len(veh),):
                raise ValueError(
                    f"accelerations must have one entry per vehicle, shape ({len(veh)},), "
                    f"got {accel.shape}"
                )
        for name, value in (
            ("time", np.asarray(self.time, dtype=np.float64)),
            ("ego", ego),
            ("vehicles", veh),
            ("lane_centers", lanes),
            ("lane_width", np.asarray(self.lane_width, dtype=np.float64)),
            ("accelerations", np.zeros(0) if accel is None else accel),
        ):
            if np.isfinite(value).all():
                continue
            bad = np.argwhere(~np.isfinite(np.atleast_1d(value)))[0]
            where = f"[{', '.join(str(int(i)) for i in bad)}]" if value.ndim else ""
            raise ValueError(
                f"Observation.{name}{where} is not finite ({np.atleast_1d(value)[tuple(bad)]}); "
                "refusing a NaN or inf measurement"
            )
        object.__setattr__(self, "ego", ego)
        object.__setattr__(self, "vehicles", veh)
        object.__setattr__(self, "lane_centers", lanes)
        object.__setattr__(self, "accelerations", accel)

    @property
    def n_lanes(self) -> int:
        return int(self.lane_centers.size)

    def lane_of(self, y: float | np.ndarray) -> np.ndarray | int:
        """Index of the closest lane centre for one or many y values."""
        idx = np.argmin(np.abs(np.asarray(y)[..., None] - self.lane_centers), axis=-1)
        return int(idx) if np.ndim(idx) == 0 else idx

    def ego_state(self) -> dict[str, np.ndarray]:
        """The measured ego state ``x(t)`` as the OCPs' named float32 components."""
        return dict(zip(("x", "y", "theta", "v"), self.ego.astype(np.float32), strict=True))

    @property
    def ego_lane(self) -> int:
        """The lane whose centre is closest to the ego (not the builder's target lane)."""
        return int(self.lane_of(self.ego[1]))

    def vehicles_in_lane(self, lane: int) -> np.ndarray:
        """Rows of :attr:`vehicles` whose closest lane is ``lane``.

        This is the controller's lane membership (the Primitive Assigner picks leaders and
        followers with it): each car is in exactly one lane. The experiment's metrics use
        body overlap instead (:func:`mpcbuilder.driving.envs.gaps.lane_members`), where a
        car straddling a line is in both; the episode log records the gaps by both.
        """
        if len(self.vehicles) == 0:
            return self.vehicles
        return self.vehicles[self.lane_of(self.vehicles[:, 1]) == lane]

    def _nearest(self, lane: int, ahead: bool) -> int | None:
        """Row of the nearest vehicle ahead of (or else behind or level with) the ego's
        centre in ``lane``; the first row on equal ``x``."""
        rows = np.flatnonzero(self.lane_of(self.vehicles[:, 1]) == lane)
        x = self.vehicles[rows, 0]
        rows = rows[x > self.ego[0]] if ahead else rows[x <= self.ego[0]]
        if len(rows) == 0:
            return None
        x = self.vehicles[rows, 0]
        return int(rows[np.argmin(x) if ahead else np.argmax(x)])

    def leader(self, lane: int) -> np.ndarray | None:
        """The nearest vehicle ahead of the ego's centre in ``lane`` (``(x, y, vx, vy)``)."""
        i = self._nearest(lane, ahead=True)
        return None if i is None else self.vehicles[i]

    def follower(self, lane: int) -> np.ndarray | None:
        """The nearest vehicle behind (or level with) the ego's centre in ``lane``."""
        i = self._nearest(lane, ahead=False)
        return None if i is None else self.vehicles[i]

    def leader_acceleration(self, lane: int) -> float | None:
        """The measured acceleration of :meth:`leader` ``(lane)`` [m/s^2] (None: no leader).

        Raises:
          ValueError: the observation carries no :attr:`accelerations`.
        """
        if self.accelerations is None:
            raise ValueError(
                "this Observation carries no accelerations: pass Observation("
                "accelerations=...) (HighwayAdapter.observe does) to predict the leader's"
            )
        i = self._nearest(lane, ahead=True)
        return None if i is None else float(self.accelerations[i])
