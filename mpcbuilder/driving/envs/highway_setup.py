"""MPC Builder configured for the paper's highway scenario.

Everything here is built from the public pieces (primitives, :class:`Penalty`,
:class:`HighwayAssigner`, :class:`Composer`); nothing is reachable only from here. Two
departures from the literal Table I forms, both measured in
``../shared/notes/closed_loop_findings.md`` and both switchable for ablations:

* ``Penalty(quadratic=shaping)``: a small ``max(0, g)^2`` term beside MPPI's indicator, so
  that once a violation is unavoidable inside the 1 s horizon the samples are still ordered
  by how much they violate (with the indicator only, every sample pays the same μ).
* ``AdaptiveCruise(brake_decel=4)``: the ACC safety distance grows with the closing speed.

The surrounding-vehicle primitive uses the keep-out ellipse (Euclidean distance cannot
both prevent contact and allow a car in the next lane; see
:class:`~mpcbuilder.primitives.SurroundingVehicles`).
"""

from __future__ import annotations

from mpcbuilder.driving.assigner import HighwayAssigner
from mpcbuilder.driving.builder import MPCBuilder
from mpcbuilder.driving.composer import Composer
from mpcbuilder.ocp import U_MAX, U_MIN, Penalty
from mpcbuilder.primitives import AdaptiveCruise, ConstantSpeed, SurroundingVehicles
from mpcbuilder.solvers.mppi import MPPI, NOISE_STD

#: The hurried passengers' speed [m/s] (highway-env's speed limit is 30).
HIGHWAY_SPEED = 30.0


def highway_assigner(
    literal: bool = False,
    n_slots: int = 6,
    v_ref: float = HIGHWAY_SPEED,
    d_acc: float = 10.0,
    time_gap: float = 1.0,
) -> HighwayAssigner:
    """The Section V-A assigner with the highway loop's primitive settings.

    Args:
      literal: use Table I's forms exactly (Euclidean PV distance, no closing-speed margin).
      n_slots: surrounding-vehicle slots (paper: 6).
      v_ref: constant-speed reference [m/s].
      d_acc, time_gap: ACC target gap ``d_acc + time_gap * v`` (literal: 20 m, 0 s).
    """
    return HighwayAssigner(
        constant_speed=ConstantSpeed(v_ref=v_ref),
        adaptive_cruise=AdaptiveCruise(
            brake_decel=float("inf") if literal else 4.0,
            d_acc=20.0 if literal else d_acc,
            time_gap=0.0 if literal else time_gap,
        ),
        vehicles=SurroundingVehicles(n_slots=n_slots, shape="euclidean" if literal else "ellipse"),
    )


def highway_builder(
    num_samples: int = 1024,
    temperature: float = 10.0,
    shaping: float = 1.0,
    literal: bool = False,
    use_switcher: bool = True,
    n_max: int = 50,
    rho: tuple[float, float] = (3.0, 3.0),
    rho_growth: float | None = None,
    include_target_cost: bool = False,
    iocp_margin: float | None = None,
    iocp_guard: float | None = None,
    n_slots: int = 6,
    **assigner_options: float,
) -> MPCBuilder:
    """An :class:`MPCBuilder` for the highway scenario.

    Args:
      num_samples: MPPI's K.
      temperature: MPPI's λ.
      shaping: weight of the quadratic constraint shaping (0 with ``literal``).
      literal: Table I's literal costs and constraints: one indicator per primitive
        (``Penalty(count="primitive")``), no shaping.
      use_switcher: False gives the LVLM2MPC baseline (direct solve).
      n_max: iOCP step limit (0: reject at once, the no-iOCP ablation).
      rho: iOCP penalty coefficients.
      rho_growth, include_target_cost, iocp_margin, iocp_guard: the iOCP's options (see
        :class:`MPCBuilder`).
      n_slots: surrounding-vehicle slots.
      **assigner_options: passed to :func:`highway_assigner` (``v_ref``, ``d_acc``, ...).
    """
    # literal: Table I as written, one indicator per primitive and no shaping
    penalty = Penalty(quadratic=0.0, count="primitive") if literal else Penalty(quadratic=shaping)
    return MPCBuilder(
        # The highway's input space, bounds and noise, explicitly (the generic defaults
        # derive the same values from the bicycle; this keeps the loop independent of them).
        solver=MPPI(
            num_samples=num_samples,
            temperature=temperature,
            noise_std=NOISE_STD,
            penalty=penalty,
        ),
        assigner=highway_assigner(literal=literal, n_slots=n_slots, **assigner_options),
        composer=Composer(u_min=U_MIN, u_max=U_MAX),
        n_max=n_max,
        rho=rho,
        rho_growth=rho_growth,
        include_target_cost=include_target_cost,
        iocp_margin=iocp_margin,
        iocp_guard=iocp_guard,
        use_switcher=use_switcher,
    )
