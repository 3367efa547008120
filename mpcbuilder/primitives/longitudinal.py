"""Longitudinal task primitives: constant speed (CS) and adaptive cruise control (ACC)."""

from __future__ import annotations

import jax.numpy as jnp

from mpcbuilder._pytree import check_shape, convert_fields, pytree_dataclass, static
from mpcbuilder.primitive import INPUTS, A, Array, Primitive, Shape, Stage

#: Default weights ``Q = (speed or gap error, a, a_dot)`` of CS and ACC. The jerk weight
#: is small because MPPI's white acceleration noise (variance 2.0) has rates of ~40 m/s^3:
#: a larger weight makes the jerk term dominate every sample's cost and the weights degenerate.
LONGITUDINAL_WEIGHTS = (0.5, 0.05, 5e-4)
#: Acceleration bounds of the tasks [m/s^2]: full braking allowed (= the actuator's -5),
#: at most 3 m/s^2 of throttle for comfort.
A_MIN, A_MAX = -5.0, 3.0


def _accel_terms(s: Stage) -> tuple[Array, Array]:
    a = s.u[A]
    return a**2, ((s.u[A] - s.u_prev[A]) / s.dt) ** 2


@pytree_dataclass
class ConstantSpeed(Primitive):
    """Constant speed (Table I, CS): track ``v_ref`` within acceleration bounds.

    ``J = Q . (||v - v_ref||^2, ||a||^2, ||a_dot||^2)``, ``g = [a_min - a, a - a_max]``,
    with ``a_dot = (a_k - a_{k-1}) / dt``.

    Attributes:
      v_ref: reference speed [m/s], default 25 (highway-env's ego start speed).
      weights: ``Q``, default ``(0.5, 0.05, 5e-4)``.
      a_min, a_max: acceleration bounds [m/s^2], default -5 and 3.
    """

    input_names = INPUTS  # reads u = (a, delta)

    v_ref: Array = 25.0
    weights: Array = LONGITUDINAL_WEIGHTS
    a_min: Array = A_MIN
    a_max: Array = A_MAX
    name: str = static("constant_speed")

    def __post_init__(self) -> None:
        convert_fields(self, ("v_ref", "weights", "a_min", "a_max"))
        check_shape(type(self).__name__, "weights", self.weights, (3,))

    def required_states(self) -> dict[str, Shape]:
        return {"v": ()}

    def inequality_names(self) -> tuple[str, ...]:
        return ("a_min", "a_max")

    def cost(self, s: Stage) -> Array:
        a2, a_rate2 = _accel_terms(s)
        q = self.weights
        return q[0] * (s.x["v"] - self.v_ref) ** 2 + q[1] * a2 + q[2] * a_rate2

    def inequality(self, s: Stage) -> Array:
        a = s.u[A]
        return jnp.stack([self.a_min - a, a - self.a_max])


@pytree_dataclass
class AdaptiveCruise(Primitive):
    """Adaptive cruise control (Table I, ACC): keep ``d_acc`` behind the leader.

    The leader is predicted at its acceleration now, held until it stops:
    ``x_pv(t) = x_lead + v_lead * tau + a_lead * tau^2 / 2`` with ``tau = t`` or, for a
    braking leader, ``tau = min(t, v_lead / -a_lead)``; the default ``a_lead = 0`` is Table
    I's leader at constant speed, ``x_pv(t) = x_lead + v_lead * t``.
    ``J = Q . (||(x_pv - x) - d_ref||^2, ||a||^2, ||a_dot||^2)`` with the target gap
    ``d_ref = d_acc + time_gap * v`` (Table I: ``time_gap = 0``, a constant ``d_acc``; a
    constant 20 m at 25 m/s is a 0.6 s time gap, so the highway loop adds one): Table I writes
    ``||x - x_pv - d_acc||``, whose sign only works for a leader behind; the gap to a
    leader ahead is ``x_pv - x``, which is what is tracked here.
    ``g = [a_min - a, a - a_max, d_safe(v) - (x_pv - x)]`` with
    ``d_safe(v) = d_safe_acc + max(0, v - v_lead)^2 / (2 * brake_decel)``: the distance
    the ego needs to brake down to the leader's speed at ``brake_decel``. With
    ``leader_decel = b_l > 0`` the leader may brake too, at ``b_l``, from now on: the
    margin is then the least distance between the two cars while both brake,
    ``closing^2 / (2 (b - b_l))`` if the ego matches the leader's speed before the leader
    stops, else the difference of the stopping distances ``v^2 / 2b - v_lead^2 / 2b_l``
    (``b_l = b`` is the responsibility-sensitive-safety distance without reaction time).
    The margin is taken at the predicted leader's speed ``v_pv(t) = v_lead + a_lead * tau``
    of each step; with ``a_lead = 0`` the prediction stays at constant speed and only the
    margin assumes its braking, which a 1 s horizon does not see by itself. With the default
    ``brake_decel = inf`` the margin vanishes, and what remains departs from Table I's
    ``d_safe^acc - ||x - x_pv||`` in one point: the distance is the *signed* gap
    ``x_pv - x``, not its norm. The two agree while the predicted leader is ahead
    (``x_pv >= x``); once a predicted ego would pass it, Table I's norm grows again and
    counts an ego more than ``d_safe_acc`` past its leader as safe, while the signed gap
    keeps the constraint violated (``d_safe - (x_pv - x) > d_safe``): a predicted path that
    passes the assigned leader within the horizon is never feasible here. A finite
    ``brake_decel`` (the highway loop uses 4 m/s^2) grows the distance with the closing
    speed, because a 1 s horizon cannot see the braking distance by itself
    (``../shared/notes/closed_loop_findings.md``).

    Attributes:
      x_lead, v_lead: leader position [m] and speed [m/s] now.
      a_lead: leader acceleration now [m/s^2], held over the horizon until the leader
        stops; default 0 (Table I: a leader at constant speed). A caller that trusts only
        measured braking passes ``min(0, a)``.
      d_acc: target centre-to-centre gap at standstill [m], default 20.
      time_gap: extra target gap per unit of ego speed [s], default 0 (Table I).
      d_safe_acc: minimum centre-to-centre gap [m], default 10 (a 5 m bumper gap).
      brake_decel: braking deceleration used for the closing-speed margin [m/s^2],
        default inf (no margin; the signed gap still departs from Table I, see above).
      leader_decel: the leader's braking the margin allows for [m/s^2], default 0 (a
        leader at constant speed).
      weights: ``Q``, default ``(0.5, 0.05, 5e-4)``.
      a_min, a_max: acceleration bounds [m/s^2], default -5 and 3.
    """

    input_names = INPUTS  # reads u = (a, delta)

    x_lead: Array = 0.0
    v_lead: Array = 0.0
    a_lead: Array = 0.0
    d_acc: Array = 20.0
    time_gap: Array = 0.0
    d_safe_acc: Array = 10.0
    brake_decel: Array = float("inf")
    leader_decel: Array = 0.0
    weights: Array = LONGITUDINAL_WEIGHTS
    a_min: Array = A_MIN
    a_max: Array = A_MAX
    name: str = static("adaptive_cruise")

    def __post_init__(self) -> None:
        convert_fields(
            self,
            (
                "x_lead",
                "v_lead",
                "a_lead",
                "d_acc",
                "time_gap",
                "d_safe_acc",
                "brake_decel",
                "leader_decel",
                "weights",
                "a_min",
                "a_max",
            ),
        )
        check_shape(type(self).__name__, "weights", self.weights, (3,))

    def required_states(self) -> dict[str, Shape]:
        return {"x": (), "v": ()}

    def inequality_names(self) -> tuple[str, ...]:
        return ("a_min", "a_max", "d_safe")

    def leader(self, t: Array) -> tuple[Array, Array]:
        """The predicted leader's ``(x_pv, v_pv)`` at time ``t`` from now (see above)."""
        a = self.a_lead
        braking = a < 0
        # A braking leader stops and stays; the wheres keep v / 0 out of the other branch,
        # and with a = 0 the prediction is bit for bit the constant-speed one.
        t_stop = jnp.where(braking, self.v_lead / jnp.where(braking, -a, 1.0), jnp.inf)
        tau = jnp.minimum(t, t_stop)
        return self.x_lead + self.v_lead * tau + 0.5 * a * tau**2, self.v_lead + a * tau

    def gap(self, s: Stage) -> Array:
        """Centre-to-centre distance to the predicted leader at this step."""
        return self.leader(s.t)[0] - s.x["x"]

    def safety_distance(self, v: Array, v_lead: Array) -> Array:
        """``d_safe`` of an ego at speed ``v`` behind a leader at ``v_lead`` (see above)."""
        b, b_lead = self.brake_decel, self.leader_decel
        closing = jnp.maximum(0.0, v - v_lead)
        rel = b - b_lead
        # The wheres keep 0 / 0 and inf * 0 out of the branch not taken (b_lead = 0, b = inf).
        safe_rel = jnp.where(rel > 0, rel, 1.0)
        safe_b_lead = jnp.where(b_lead > 0, b_lead, 1.0)
        # The ego reaches the leader's speed while the leader still moves: the closest
        # approach is the relative braking distance (b_lead = 0: the constant-speed leader).
        matched = closing**2 / (2.0 * safe_rel)
        moving = (b_lead <= 0) | ((rel > 0) & (closing / safe_rel <= v_lead / safe_b_lead))
        # Otherwise the leader stops first: the gap must hold both stopping distances.
        leader_stop = jnp.where(b_lead > 0, v_lead**2 / (2.0 * safe_b_lead), 0.0)
        stopped = jnp.maximum(0.0, v**2 / (2.0 * b) - leader_stop)
        return self.d_safe_acc + jnp.where(moving, matched, stopped)

    def safe_distance(self, s: Stage) -> Array:
        return self.safety_distance(s.x["v"], self.leader(s.t)[1])

    def cost(self, s: Stage) -> Array:
        a2, a_rate2 = _accel_terms(s)
        q = self.weights
        d_ref = self.d_acc + self.time_gap * s.x["v"]
        return q[0] * (self.gap(s) - d_ref) ** 2 + q[1] * a2 + q[2] * a_rate2

    def inequality(self, s: Stage) -> Array:
        a = s.u[A]
        return jnp.stack([self.a_min - a, a - self.a_max, self.safe_distance(s) - self.gap(s)])
