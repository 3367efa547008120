"""Lateral task primitives: lane keeping (LK) and lane changing (LC), Table I."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from mpcbuilder._pytree import check_shape, convert_fields, pytree_dataclass, static
from mpcbuilder.primitive import DELTA, INPUTS, Array, Primitive, Shape, Stage

#: Default weights ``Q = (y, theta, theta_dot, delta, delta_dot)`` of LC. Tuned for MPPI
#: with the paper's white sampling noise (std 0.1 rad on delta): the spread of sample costs
#: must stay near the temperature (10), or all weight falls on one sample. With these, a
#: 4 m lane change at 25 m/s on an empty road reaches the target lane (within 0.5 m) in
#: about 1.2 s with a peak heading of 0.18 rad and no overshoot (K = 1024, lambda = 10).
LANE_CHANGE_WEIGHTS = (0.5, 50.0, 2.0, 1.0, 0.05)
#: Default weights of LK: ten times stiffer in y and twice in heading than LC. Lane keeping
#: must hold the lane while another cost term dominates: in an iOCP whose target gap is
#: closed, LC's weights let MPPI trade 3.5 m of lateral drift for longitudinal distance
#: (heading away reduces forward speed); these keep it within 0.5 m, settle a 1 m offset
#: in 0.65 s without overshoot, and still allow an evasive move when a vehicle's keep-out
#: penalty (mu = 100 per step) is at stake (tests/test_highway_loop.py, seed 3).
LANE_KEEP_WEIGHTS = (5.0, 100.0, 4.0, 1.0, 0.05)

#: Road bounds on the ego centre for highway-env's 3-lane road (centres 0, 4, 8 m, lanes
#: 4 m wide, road from -2 to 10 m), keeping the 2 m wide car on the asphalt.
ROAD_Y_MIN, ROAD_Y_MAX = -1.0, 9.0
#: Steering bound of the task [rad] (tighter than the actuator's +-pi/4). It must sit well
#: outside MPPI's sampling noise (std 0.1 rad, the paper's variance 0.01): a bound of 0.1
#: would make a third of the perturbed steps pay mu. 0.3 rad is 3 sigma, and still far
#: beyond what highway driving needs (a lane change at 25 m/s peaks near 0.03 rad).
DELTA_BOUND = 0.3


def _lateral_cost(s: Stage, y_ref: Array, q: Array) -> Array:
    """``{||y - y_ref||^2 + ||theta||^2 + ||theta_dot||^2 + ||delta||^2 + ||delta_dot||^2}_Q``."""
    delta = s.u[DELTA]
    delta_rate = (s.u[DELTA] - s.u_prev[DELTA]) / s.dt
    terms = (
        (s.x["y"] - y_ref) ** 2,
        s.x["theta"] ** 2,
        s.dx["theta"] ** 2,
        delta**2,
        delta_rate**2,
    )
    return sum(q[i] * t for i, t in enumerate(terms))


def _lateral_bounds(s: Stage, y_min, y_max, delta_min, delta_max) -> Array:
    y, delta = s.x["y"], s.u[DELTA]
    return jnp.stack([y_min - y, y - y_max, delta_min - delta, delta - delta_max])


_BOUND_NAMES = ("y_min", "y_max", "delta_min", "delta_max")


@pytree_dataclass
class LaneKeep(Primitive):
    """Lane keeping (Table I, LK): track the lane centre ``y_ref`` within road bounds.

    ``J = Q . (||y - y_ref||^2, ||theta||^2, ||theta_dot||^2, ||delta||^2,
    ||delta_dot||^2)``; Table I writes ``||y||^2`` in lane coordinates, here ``y`` is
    global, so the lane centre ``y_ref`` is subtracted. ``theta`` is measured from the
    road direction (a straight road along x). ``theta_dot`` is the model's yaw rate
    ``f_theta(x, u)``; ``delta_dot = (delta_k - delta_{k-1}) / dt``.

    ``g = [y_min - y, y - y_max, delta_min - delta, delta - delta_max]``.

    Attributes:
      y_ref: lane-centre y [m], default 0.
      weights: ``Q``, default ``LANE_KEEP_WEIGHTS = (5, 100, 4, 1, 0.05)``.
      y_min, y_max: bounds on the ego centre y [m], default -1 and 9 (3-lane road).
      delta_min, delta_max: steering bounds [rad], default -0.3 and 0.3.
    """

    input_names = INPUTS  # reads u = (a, delta)

    y_ref: Array = 0.0
    weights: Array = LANE_KEEP_WEIGHTS
    y_min: Array = ROAD_Y_MIN
    y_max: Array = ROAD_Y_MAX
    delta_min: Array = -DELTA_BOUND
    delta_max: Array = DELTA_BOUND
    name: str = static("lane_keep")

    def __post_init__(self) -> None:
        convert_fields(self, ("y_ref", "weights", "y_min", "y_max", "delta_min", "delta_max"))
        check_shape(type(self).__name__, "weights", self.weights, (5,))

    def required_states(self) -> dict[str, Shape]:
        return {"y": (), "theta": ()}

    def inequality_names(self) -> tuple[str, ...]:
        return _BOUND_NAMES

    def cost(self, s: Stage) -> Array:
        return _lateral_cost(s, self.y_ref, self.weights)

    def inequality(self, s: Stage) -> Array:
        return _lateral_bounds(s, self.y_min, self.y_max, self.delta_min, self.delta_max)


@pytree_dataclass
class LaneChange(Primitive):
    """Lane changing (Table I, LC): LK's cost towards the target lane, plus gap constraints.

    The cost and the road/steering bounds are those of :class:`LaneKeep` with ``y_ref``
    the target lane centre. Table I adds ``d_safe^lc - ||x - x_pv||`` for the vehicles of
    the target lane: here ``n_gap`` slots (default 2: the leader and the follower in the
    target lane), each predicted at constant speed, ``x_pv(t) = gap_x + gap_v * t``, with
    an ``gap_active`` mask (an inactive slot reports ``g = -d_safe_lc``, i.e. satisfied).
    The distance is longitudinal only, as in the table: it does not depend on how far
    the ego already is into the target lane.

    Attributes:
      y_ref: target lane-centre y [m].
      gap_x, gap_v: x [m] and speed [m/s] of the target-lane vehicles, shape ``(n_gap,)``.
      gap_active: which gap slots hold a vehicle, shape ``(n_gap,)``.
      d_safe_lc: minimum centre-to-centre longitudinal distance [m], default 10
        (a 5 m bumper gap for 5 m cars).
      weights: ``Q``, default ``LANE_CHANGE_WEIGHTS = (0.5, 50, 2, 1, 0.05)``.
      y_min, y_max, delta_min, delta_max: as in :class:`LaneKeep`.
      n_gap: number of gap slots (static), default 2.
    """

    input_names = INPUTS  # reads u = (a, delta)

    y_ref: Array = 4.0
    gap_x: Array | None = None
    gap_v: Array | None = None
    gap_active: Array | None = None
    d_safe_lc: Array = 10.0
    weights: Array = LANE_CHANGE_WEIGHTS
    y_min: Array = ROAD_Y_MIN
    y_max: Array = ROAD_Y_MAX
    delta_min: Array = -DELTA_BOUND
    delta_max: Array = DELTA_BOUND
    n_gap: int = static(2)
    name: str = static("lane_change")

    def __post_init__(self) -> None:
        if self.gap_x is None:
            object.__setattr__(self, "gap_x", np.zeros((self.n_gap,), np.float32))
        if self.gap_v is None:
            object.__setattr__(self, "gap_v", np.zeros((self.n_gap,), np.float32))
        if self.gap_active is None:
            object.__setattr__(self, "gap_active", np.zeros((self.n_gap,), bool))
        convert_fields(
            self,
            (
                "y_ref",
                "gap_x",
                "gap_v",
                "d_safe_lc",
                "weights",
                "y_min",
                "y_max",
                "delta_min",
                "delta_max",
            ),
            bools=("gap_active",),
        )
        cls = type(self).__name__
        check_shape(cls, "weights", self.weights, (5,))
        for f in ("gap_x", "gap_v", "gap_active"):
            check_shape(cls, f, getattr(self, f), (self.n_gap,))

    def required_states(self) -> dict[str, Shape]:
        return {"x": (), "y": (), "theta": ()}

    def inequality_names(self) -> tuple[str, ...]:
        return _BOUND_NAMES + tuple(f"gap[{i}]" for i in range(self.n_gap))

    def cost(self, s: Stage) -> Array:
        return _lateral_cost(s, self.y_ref, self.weights)

    def inequality(self, s: Stage) -> Array:
        bounds = _lateral_bounds(s, self.y_min, self.y_max, self.delta_min, self.delta_max)
        x_pv = self.gap_x + self.gap_v * s.t
        gap = self.d_safe_lc - jnp.abs(s.x["x"] - x_pv)
        gap = jnp.where(self.gap_active, gap, -self.d_safe_lc)
        return jnp.concatenate([bounds, gap])
