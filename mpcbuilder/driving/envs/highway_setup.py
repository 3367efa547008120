"""MPC Builder configured for the paper's highway scenario.

Everything here is built from the public pieces (primitives, :class:`Penalty`,
:class:`HighwayAssigner`, :class:`Composer`); nothing is reachable only from here. The
tuned configuration departs from the paper's literal forms in eight places
(:data:`LITERAL_PARTS`), each revertible alone for ablations (``literal=("shaping",)``)
and measured in ``docs/results/`` (first found in ``../shared/notes/closed_loop_findings.md``):

* ``Penalty(count="each")``: MPPI's indicator counts each violated entry, not one per
  primitive, so a sample violating two gaps pays more than one violating one;
* ``Penalty(quadratic=shaping)``: a small ``max(0, g)^2`` term beside the indicator, so
  that once a violation is unavoidable inside the 1 s horizon the samples are still ordered
  by how much they violate (with the indicator only, every sample pays the same μ);
* ``AdaptiveCruise(brake_decel=4)``: the ACC safety distance grows with the closing speed;
* ``AdaptiveCruise(d_acc=10, time_gap=1)``: the ACC gap grows with speed (Table I: 20 m);
* ``SurroundingVehicles(shape="ellipse")``: a keep-out ellipse (Euclidean distance cannot
  both prevent contact and allow a car in the next lane; see
  :class:`~mpcbuilder.primitives.SurroundingVehicles`);
* ``AdaptiveCruise(leader_decel=4)`` and ``HighwayAssigner(engage_at_safe_distance=True)``:
  the ACC's safety distance allows for a leader braking as hard as the ego is assumed to,
  and the ACC takes over as soon as that distance reaches the leader (Table I: a leader at
  constant speed, engaged within ``2 d_ref``). The rear-end collisions found at scale were
  behind leaders braking hard (``docs/at_scale.md``);
* ``SurroundingVehicles(heading="theta")``: the keep-out region grows with the bounding
  boxes of the turned bodies (Table I: centre to centre, blind to heading), against the
  near misses of an ego turned back across a line (``docs/at_scale.md``);
* ``MPCBuilder(iocp_margin=1)``: the iOCP aims 1 m inside the target's feasible set
  (Algorithm 1: a penalty on ``g_B`` itself), against the rejections of gaps it opened too
  slowly (``docs/design/iocp.md``).

Beyond the paper, and not a Table I form (so not a literal part): the planner's IDLE
during a lane change continues it (:data:`HIGHWAY_IDLE_CONTINUES`).
"""

from __future__ import annotations

from collections.abc import Collection
from typing import Literal

from mpcbuilder.driving.assigner import HighwayAssigner
from mpcbuilder.driving.builder import MPCBuilder
from mpcbuilder.driving.composer import Composer
from mpcbuilder.ocp import U_MAX, U_MIN, Penalty
from mpcbuilder.primitives import (
    AdaptiveCruise,
    ConstantSpeed,
    KinematicBicycle,
    SurroundingVehicles,
)
from mpcbuilder.solvers.mppi import MPPI, NOISE_STD

#: The hurried passengers' speed [m/s] (highway-env's speed limit is 30).
HIGHWAY_SPEED = 30.0
#: The highway loop's iOCP step limit (5 s at 20 Hz; the paper's n_max is 50): 7 of the 9
#: switches rejected at 50 were gaps the iOCP was still opening (``docs/design/iocp.md``).
HIGHWAY_N_MAX = 100
#: How far inside the target's feasible set the highway loop's iOCP aims [m] (Algorithm 1:
#: 0): at 300 seeds, with turned bodies, assisted / rejected 128 / 66 against 102 / 87
#: (``docs/design/iocp.md``).
HIGHWAY_IOCP_MARGIN = 1.0
#: Whether IDLE while a lane change is in progress continues it in the highway loop
#: (``MPCBuilder``'s default: False, it becomes "keep the target lane", which drops the
#: lane change's gap constraints and abort test): with turned bodies and the margin, at
#: 300 seeds 2 / 792 unsafe lane changes against 4 / 809 (``docs/at_scale.md``).
HIGHWAY_IDLE_CONTINUES = True


#: Table I's forms the tuned configuration departs from, each revertible alone:
#: ``indicator`` (one violation indicator per primitive instead of one per violated
#: entry), ``shaping`` (no ``max(0, g)^2`` ordering term), ``closing_speed`` (the ACC's
#: safety distance without the closing-speed margin), ``time_gap`` (the ACC's 20 m gap
#: instead of ``10 m + 1 s * v``), ``euclidean`` (the surrounding vehicles' Euclidean
#: distance instead of the keep-out ellipse), ``braking_leader`` (the ACC's leader at
#: constant speed and the ACC engaged within ``2 d_ref``, instead of a leader that may
#: brake at :data:`LEADER_DECEL` and an ACC engaged at its safety distance),
#: ``turned_bodies`` (the keep-out region blind to the bodies' headings), ``iocp_margin``
#: (Algorithm 1's iOCP penalty on ``g_B`` instead of ``g_B +`` :data:`HIGHWAY_IOCP_MARGIN`).
LITERAL_PARTS = (
    "indicator",
    "shaping",
    "closing_speed",
    "time_gap",
    "euclidean",
    "braking_leader",
    "turned_bodies",
    "iocp_margin",
)
#: The leader's braking the tuned ACC's safety distance allows for [m/s^2]: the ego's own
#: assumed braking (``AdaptiveCruise.brake_decel``).
LEADER_DECEL = 4.0


def literal_parts(literal: bool | Collection[str]) -> frozenset[str]:
    """The Table I forms taken literally: all for True, none for False, else those named.

    Raises:
      ValueError: a name not in :data:`LITERAL_PARTS`.
    """
    if isinstance(literal, bool):
        return frozenset(LITERAL_PARTS if literal else ())
    parts = frozenset(literal)
    unknown = sorted(parts - set(LITERAL_PARTS))
    if unknown:
        raise ValueError(f"unknown literal parts {unknown}; choose from {list(LITERAL_PARTS)}")
    return parts


def acc_leader(
    literal: bool | Collection[str],
    leader_decel: float | None = None,
    engage_at_safe_distance: bool | None = None,
) -> tuple[float, bool]:
    """The ACC's ``(leader_decel, engage_at_safe_distance)``: the values given, and where
    one is None, the tuned one (:data:`LEADER_DECEL`, True), or Table I's (0, False) when
    ``literal`` takes the ``braking_leader`` part literally."""
    paper = "braking_leader" in literal_parts(literal)
    if leader_decel is None:
        leader_decel = 0.0 if paper else LEADER_DECEL
    if engage_at_safe_distance is None:
        engage_at_safe_distance = not paper
    return float(leader_decel), bool(engage_at_safe_distance)


def turned_bodies_for(literal: bool | Collection[str], turned_bodies: bool | None = None) -> bool:
    """Whether the keep-out region turns the bodies: ``turned_bodies``, or where None, the
    tuned True unless ``literal`` takes the ``turned_bodies`` part literally."""
    if turned_bodies is None:
        return "turned_bodies" not in literal_parts(literal)
    return bool(turned_bodies)


def iocp_margin_for(literal: bool | Collection[str], iocp_margin: float | None = None) -> float:
    """The iOCP's margin [m]: ``iocp_margin``, or where None, :data:`HIGHWAY_IOCP_MARGIN`
    unless ``literal`` takes the ``iocp_margin`` part literally (0: Algorithm 1's)."""
    if iocp_margin is None:
        return 0.0 if "iocp_margin" in literal_parts(literal) else HIGHWAY_IOCP_MARGIN
    return float(iocp_margin)


def highway_assigner(
    literal: bool | Collection[str] = False,
    n_slots: int = 6,
    v_ref: float = HIGHWAY_SPEED,
    d_acc: float = 10.0,
    time_gap: float = 1.0,
    leader_decel: float | None = None,
    engage_at_safe_distance: bool | None = None,
    predict_leader_braking: bool = False,
    turned_bodies: bool | None = None,
    task_lane_leader: bool = False,
) -> HighwayAssigner:
    """The Section V-A assigner with the highway loop's primitive settings.

    Args:
      literal: Table I's forms: True for all of them (Euclidean PV distance, no
        closing-speed margin, the 20 m ACC gap, a constant-speed leader), or the
        :data:`LITERAL_PARTS` to revert.
      n_slots: surrounding-vehicle slots (paper: 6).
      v_ref: constant-speed reference [m/s].
      d_acc, time_gap: ACC target gap ``d_acc + time_gap * v`` (literal: 20 m, 0 s).
      leader_decel: the leader's braking the ACC's safety distance allows for [m/s^2]
        (:class:`~mpcbuilder.primitives.AdaptiveCruise`; 0: a constant-speed leader).
        None: :data:`LEADER_DECEL`, or 0 when ``braking_leader`` is taken literally.
      engage_at_safe_distance: the ACC's reach grows with its safety distance
        (:class:`~mpcbuilder.driving.HighwayAssigner`; False: the paper's ``2 d_ref``).
        None: True, or False when ``braking_leader`` is taken literally.
      predict_leader_braking: the ACC predicts its leader at the leader's measured
        braking (:class:`~mpcbuilder.driving.HighwayAssigner`; False: at constant speed).
      turned_bodies: the surrounding vehicles' keep-out region accounts for the bodies'
        headings (:class:`~mpcbuilder.primitives.SurroundingVehicles` with ``heading``;
        False: centre to centre, blind to heading). None: True, or False when
        ``turned_bodies`` is taken literally.
      task_lane_leader: a keep-lane task's ACC follows the kept lane's leader when it is
        nearer than the ego lane's (:class:`~mpcbuilder.driving.HighwayAssigner`).
    """
    parts = literal_parts(literal)
    gap = "time_gap" in parts
    leader_decel, engage_at_safe_distance = acc_leader(
        literal, leader_decel, engage_at_safe_distance
    )
    return HighwayAssigner(
        constant_speed=ConstantSpeed(v_ref=v_ref),
        adaptive_cruise=AdaptiveCruise(
            brake_decel=float("inf") if "closing_speed" in parts else 4.0,
            d_acc=20.0 if gap else d_acc,
            time_gap=0.0 if gap else time_gap,
            leader_decel=leader_decel,
        ),
        vehicles=SurroundingVehicles(
            n_slots=n_slots,
            shape="euclidean" if "euclidean" in parts else "ellipse",
            heading="theta" if turned_bodies_for(literal, turned_bodies) else None,
        ),
        engage_at_safe_distance=engage_at_safe_distance,
        predict_leader_braking=predict_leader_braking,
        task_lane_leader=task_lane_leader,
    )


def highway_builder(
    num_samples: int = 1024,
    temperature: float = 10.0,
    shaping: float = 1.0,
    literal: bool | Collection[str] = False,
    use_switcher: bool = True,
    n_max: int = HIGHWAY_N_MAX,
    rho: tuple[float, float] = (3.0, 3.0),
    rho_growth: float | None = None,
    include_target_cost: bool = False,
    iocp_margin: float | None = None,
    iocp_guard: float | None = None,
    lesser_evil: bool = True,
    self_iocp: bool | Literal["keep_lane"] = True,
    abort_solves_keep: bool = False,
    abort_only_for_target_lane: bool = False,
    idle_continues: bool | None = None,
    n_slots: int = 6,
    min_ess: float = 0.0,
    mppi_iterations: int = 1,
    trig: str = "xla",
    **assigner_options: float,
) -> MPCBuilder:
    """An :class:`MPCBuilder` for the highway scenario.

    Args:
      num_samples: MPPI's K.
      temperature: MPPI's λ.
      shaping: weight of the quadratic constraint shaping (0 with ``literal``).
      literal: Table I's literal costs and constraints: True for all of
        :data:`LITERAL_PARTS` (one indicator per primitive, ``Penalty(count="primitive")``,
        no shaping, and the assigner's literal forms), or the parts to revert alone.
      use_switcher: False gives the LVLM2MPC baseline (direct solve).
      n_max: iOCP step limit (0: reject at once, the no-iOCP ablation); default
        :data:`HIGHWAY_N_MAX`, twice the paper's 50.
      rho: iOCP penalty coefficients.
      rho_growth, include_target_cost, iocp_guard: the iOCP's options (see
        :class:`MPCBuilder`).
      iocp_margin: how far inside the target's feasible set the iOCP aims [m] (see
        :class:`MPCBuilder`; 0: Algorithm 1's penalty on ``g_B``). None:
        :data:`HIGHWAY_IOCP_MARGIN`, or 0 when ``iocp_margin`` is taken literally.
      lesser_evil: the switcher's lesser-evil rule, on by default here (a departure from
        Algorithm 2, see :class:`MPCBuilder`): without it, a lane change out of a lane
        whose leader is too close is refused for the very constraint it would escape,
        and the iOCP brakes behind that leader until the gap is all but closed
        (``docs/design/iocp.md``).
      self_iocp: Algorithm 2's ``iOCP(O, O)`` for a task being executed that turned
        infeasible with no switch pending (see :class:`MPCBuilder`); False solves the
        task as it is; ``"keep_lane"`` assists a kept lane only.
      abort_solves_keep: the abort test checks keeping the origin lane with a plan of its
        own (see :class:`MPCBuilder`); False checks it with the lane change's inputs.
      abort_only_for_target_lane: a lane change failing only on its longitudinal
        constraints is not aborted (see :class:`MPCBuilder`).
      idle_continues: IDLE while a lane change is in progress continues it, with its gap
        constraints and abort test (see :class:`MPCBuilder`); False: it becomes "keep the
        target lane". None: :data:`HIGHWAY_IDLE_CONTINUES`.
      n_slots: surrounding-vehicle slots.
      min_ess: MPPI's floor on the effective sample size as a fraction of K (0: none;
        see :class:`~mpcbuilder.solvers.MPPI`).
      mppi_iterations: MPPI updates per control step from the same state (default 1,
        the paper's; see :class:`~mpcbuilder.solvers.MPPI`'s ``iterations``). Each
        update costs one step's sampling again.
      trig: how the ego's bicycle computes sin/cos
        (:class:`~mpcbuilder.primitives.KinematicBicycle`): ``"xla"`` (default) or the
        faster ``"polynomial"``.
      **assigner_options: passed to :func:`highway_assigner` (``v_ref``, ``d_acc``, ...).
    """
    parts = literal_parts(literal)
    margin = iocp_margin_for(literal, iocp_margin)
    penalty = Penalty(
        quadratic=0.0 if "shaping" in parts else shaping,
        count="primitive" if "indicator" in parts else "each",
    )
    return MPCBuilder(
        # The highway's input space, bounds and noise, explicitly (the generic defaults
        # derive the same values from the bicycle; this keeps the loop independent of them).
        solver=MPPI(
            num_samples=num_samples,
            temperature=temperature,
            noise_std=NOISE_STD,
            penalty=penalty,
            min_ess=min_ess,
            iterations=mppi_iterations,
        ),
        assigner=highway_assigner(literal=literal, n_slots=n_slots, **assigner_options),
        composer=Composer(ego=KinematicBicycle(trig=trig), u_min=U_MIN, u_max=U_MAX),
        n_max=n_max,
        rho=rho,
        rho_growth=rho_growth,
        include_target_cost=include_target_cost,
        iocp_margin=margin or None,  # 0: no margin leaf, the paper's iOCP exactly
        iocp_guard=iocp_guard,
        lesser_evil=lesser_evil,
        self_iocp=self_iocp,
        abort_solves_keep=abort_solves_keep,
        abort_only_for_target_lane=abort_only_for_target_lane,
        idle_continues=HIGHWAY_IDLE_CONTINUES if idle_continues is None else idle_continues,
        use_switcher=use_switcher,
    )
