"""The assigner's and the composer's settings as one pytree: :class:`Templates`.

:class:`~mpcbuilder.driving.assigner.HighwayAssigner` carries template primitives (their
weights, bounds and safety distances) and fills in the numbers of the moment;
:class:`~mpcbuilder.driving.composer.Composer` adds the ego model, the input box, ``dt``
and the horizon. :func:`templates` reads both into one frozen pytree, so that the batched
assigner (:func:`~mpcbuilder.driving.batched.assign.assign`) takes them as an argument:
the templates' numbers are leaves (a new weight does not recompile), their structure
(``n_slots``, the keep-out shape, ``n_gap``, the horizon) is static, as it is in the host
OCPs. ``highway_assigner()`` and its literal variants give their templates unchanged.
"""

from __future__ import annotations

from typing import Any

from mpcbuilder._pytree import as_float, pytree_dataclass, static
from mpcbuilder.driving.assigner import HighwayAssigner
from mpcbuilder.driving.composer import Composer
from mpcbuilder.ocp import OCP
from mpcbuilder.primitive import Primitive, compose
from mpcbuilder.primitives import (
    AdaptiveCruise,
    ConstantSpeed,
    LaneChange,
    LaneKeep,
    SurroundingVehicles,
)

__all__ = ["Templates", "templates"]

Array = Any


@pytree_dataclass
class Templates:
    """Everything the batched assigner needs besides the scene and the task.

    Attributes:
      lane_keep, lane_change, constant_speed, adaptive_cruise, vehicles: the assigner's
        template primitives (:class:`HighwayAssigner`'s fields).
      perception_range: the assigner's range for the safety slots [m] (float32).
      ego: the composer's ego-dynamics primitive.
      u_min, u_max: the input box the composer's OCPs get (its own, or the model's).
      dt: Δτ [s].
      horizon: N (static).
      engage_at_safe_distance: the assigner's ACC reach rule (static; see
        :class:`HighwayAssigner`).
      predict_leader_braking: the ACC's leader at its measured braking (static; see
        :class:`HighwayAssigner`).
      task_lane_leader: the ACC's leader may be the kept lane's (static; see
        :class:`HighwayAssigner`).
    """

    lane_keep: LaneKeep
    lane_change: LaneChange
    constant_speed: ConstantSpeed
    adaptive_cruise: AdaptiveCruise
    vehicles: SurroundingVehicles
    perception_range: Array
    ego: Primitive
    u_min: Array
    u_max: Array
    dt: Array
    horizon: int = static(20)
    engage_at_safe_distance: bool = static(False)
    predict_leader_braking: bool = static(False)
    task_lane_leader: bool = static(False)


def templates(
    assigner: HighwayAssigner | None = None, composer: Composer | None = None
) -> Templates:
    """The :class:`Templates` of a host assigner and composer.

    The input box is resolved as the composer's OCPs resolve it (the composer's
    ``u_min``/``u_max``, else the box the model declares), from one host OCP.

    Args:
      assigner: default ``HighwayAssigner()``; the experiment's is
        :func:`~mpcbuilder.driving.envs.highway_setup.highway_assigner`.
      composer: default ``Composer()``.

    Returns:
      The templates.

    Example:
      >>> t = templates()
      >>> t.horizon, t.vehicles.n_slots, t.u_max.tolist()
      (20, 6, [5.0, 0.7853981852531433])
    """
    a = HighwayAssigner() if assigner is None else assigner
    c = Composer() if composer is None else composer
    model = compose(c.ego, a.lane_keep, a.constant_speed, a.vehicles)
    box = OCP(model, u_min=c.u_min, u_max=c.u_max, dt=c.dt, horizon=c.horizon)
    return Templates(
        lane_keep=a.lane_keep,
        lane_change=a.lane_change,
        constant_speed=a.constant_speed,
        adaptive_cruise=a.adaptive_cruise,
        vehicles=a.vehicles,
        perception_range=as_float(a.perception_range),
        ego=c.ego,
        u_min=box.u_min,
        u_max=box.u_max,
        dt=box.dt,
        horizon=box.horizon,
        engage_at_safe_distance=a.engage_at_safe_distance,
        predict_leader_braking=a.predict_leader_braking,
        task_lane_leader=a.task_lane_leader,
    )
