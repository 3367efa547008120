"""The Primitive Assigner and the MPC Composer as one pure JAX function: :func:`assign`.

:class:`~mpcbuilder.driving.assigner.HighwayAssigner` picks a structure per task (``LaneKeep``
or ``LaneChange``, ``ConstantSpeed`` or ``AdaptiveCruise``), so episodes in different
tasks compile apart. :func:`assign` returns the one superset structure that holds every
task::

    ego ⊕ OneOf((LaneKeep, LaneChange), "lateral")
        ⊕ OneOf((ConstantSpeed, AdaptiveCruise), "longitudinal") ⊕ SurroundingVehicles

with the choices as traced indices (:class:`~mpcbuilder.OneOf`) and every number computed
by the host assigner's rules, in JAX:

* lateral: index 1 for a lane change; ``y_ref`` the task lane's centre; the lane
  change's gap slots hold the task lane's leader and follower (``x``, ``vx``, active);
* longitudinal: index 1 (ACC behind the ego lane's leader, or with ``task_lane_leader``
  the kept lane's when nearer, ``x_lead``, ``v_lead = vx``, with
  ``predict_leader_braking`` ``a_lead = min(0, a)``)
  when that leader exists and ``x_lead - x_ego <= 2 (d_acc + time_gap * v_ego)`` (or the
  longer reach of ``engage_at_safe_distance``), else 0 (the constant-speed template as it
  is);
* safety: the ``n_slots`` nearest perceived vehicles within the assigner's
  ``perception_range`` (Euclidean, a stable sort over the observation's order), the rest
  of the slots zero and inactive.

The chosen options are the host's primitives with the host's numbers, so the costs, the
MPPI cost and the feasibility check are the host OCP's (``tests/batched``). ``jit`` and
``vmap`` apply (:func:`assign_batch` gives a batch that
:class:`~mpcbuilder.solvers.batch.BatchSolver` steps); scene, task and template numbers
are leaves, so one compilation serves every task.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from mpcbuilder._pytree import DTYPE
from mpcbuilder.driving.batched.neighbours import follower, lane_of, leader, leader_index
from mpcbuilder.driving.batched.observe import Perceived
from mpcbuilder.driving.batched.tasks import TaskArrays
from mpcbuilder.driving.batched.templates import Templates
from mpcbuilder.ocp import OCP
from mpcbuilder.one_of import OneOf
from mpcbuilder.primitive import compose
from mpcbuilder.primitives import SurroundingVehicles
from mpcbuilder.solvers.batch import Stacked

__all__ = [
    "LATERAL",
    "LONGITUDINAL",
    "assign",
    "assign_batch",
    "assign_target_lane",
    "lateral",
    "longitudinal",
    "safety",
]

Array = Any

#: The names of the two OneOf primitives (their constraints are ``"lateral/lane_change/..."``).
LATERAL, LONGITUDINAL = "lateral", "longitudinal"


def _f32(value: Array) -> Array:
    return jnp.asarray(value, DTYPE)


def lateral(p: Perceived, task: TaskArrays, t: Templates) -> OneOf:
    """``OneOf((LaneKeep, LaneChange))`` for ``task``, as :meth:`HighwayAssigner.lateral`."""
    y_ref = _f32(p.lane_centers[task.lane])
    n = t.lane_change.n_gap
    found = [leader(p, task.lane), follower(p, task.lane)][:n]
    pad = [(jnp.zeros((4,), p.vehicles.dtype), jnp.zeros((), bool))] * (n - len(found))
    rows = [r for r, _ in found + pad]
    flags = [f for _, f in found + pad]
    keep = dataclasses.replace(t.lane_keep, y_ref=y_ref)
    change = dataclasses.replace(
        t.lane_change,
        y_ref=y_ref,
        gap_x=_f32(jnp.stack([r[0] for r in rows]) if n else jnp.zeros((0,))),
        gap_v=_f32(jnp.stack([r[2] for r in rows]) if n else jnp.zeros((0,))),
        gap_active=jnp.stack(flags) if n else jnp.zeros((0,), bool),
    )
    index = jnp.asarray(task.is_lane_change).astype(jnp.int32)
    return OneOf((keep, change), index=index, name=LATERAL)


def longitudinal(p: Perceived, t: Templates, task: TaskArrays | None = None) -> OneOf:
    """``OneOf((ConstantSpeed, AdaptiveCruise))``, as :meth:`HighwayAssigner.longitudinal`
    (``task`` matters only with ``t.task_lane_leader``, as there)."""
    lane = lane_of(p.ego[1], p.lane_centers)
    i, found = leader_index(p, lane)
    if t.task_lane_leader and task is not None:  # HighwayAssigner.leader_lane
        j, found_kept = leader_index(p, task.lane)
        nearer = ~found | (p.vehicles[j, 0] < p.vehicles[i, 0])
        kept = ~task.is_lane_change & (task.lane != lane) & found_kept & nearer
        i, found = jnp.where(kept, j, i), found | kept
    row = jnp.where(found, p.vehicles[i], 0.0)
    acc = t.adaptive_cruise
    dtype = p.ego.dtype  # the comparison in the scene's precision (the host's: float64)
    d_ref = jnp.asarray(acc.d_acc, dtype) + jnp.asarray(acc.time_gap, dtype) * p.ego[3]
    reach = 2.0 * d_ref
    if t.engage_at_safe_distance:
        reach = jnp.maximum(reach, acc.safety_distance(p.ego[3], row[2]).astype(dtype) + d_ref)
    use = found & (row[0] - p.ego[0] <= reach)
    cruise = dataclasses.replace(acc, x_lead=_f32(row[0]), v_lead=_f32(row[2]))
    if t.predict_leader_braking:
        if p.accelerations is None:
            raise ValueError(
                "predict_leader_braking needs Perceived.accelerations (observe() fills them)"
            )
        a_lead = jnp.minimum(0.0, jnp.where(found, p.accelerations[i], 0.0))
        cruise = dataclasses.replace(cruise, a_lead=_f32(a_lead))
    return OneOf((t.constant_speed, cruise), index=use.astype(jnp.int32), name=LONGITUDINAL)


def safety(p: Perceived, t: Templates) -> SurroundingVehicles:
    """The surrounding-vehicle slots, as :meth:`HighwayAssigner.safety`."""
    n = t.vehicles.n_slots
    rows, valid = p.vehicles, p.valid
    short = n - rows.shape[0]
    if short > 0:  # fewer candidates than slots: pad with masked rows
        rows = jnp.concatenate([rows, jnp.zeros((short, 4), rows.dtype)])
        valid = jnp.concatenate([valid, jnp.zeros((short,), bool)])
    d = jnp.hypot(rows[:, 0] - p.ego[0], rows[:, 1] - p.ego[1])
    key = jnp.where(valid & (d <= t.perception_range), d, jnp.inf)
    order = jnp.argsort(key, stable=True)[:n]
    active = jnp.isfinite(key[order])
    cols = _f32(jnp.where(active[:, None], rows[order], 0.0)).T
    return dataclasses.replace(
        t.vehicles, x=cols[0], y=cols[1], vx=cols[2], vy=cols[3], active=active
    )


def assign(p: Perceived, task: TaskArrays, t: Templates) -> OCP:
    """The superset OCP of ``task`` now: the host assigner's choices and numbers.

    Args:
      p: the observation arrays (:func:`~mpcbuilder.driving.batched.observe.observe`).
      task: the task as arrays (:func:`~mpcbuilder.driving.batched.tasks.task_arrays`).
      t: the assigner's and composer's settings
        (:func:`~mpcbuilder.driving.batched.templates.templates`).

    Returns:
      ``OCP(ego ⊕ lateral ⊕ longitudinal ⊕ safety)`` with the composer's bounds, ``dt``
      and horizon; its tree structure is the same for every scene and task.

    Example:
      >>> from mpcbuilder.driving.batched import observe, task_arrays, templates
      >>> from mpcbuilder.driving.tasks import Task
      >>> from mpcbuilder.driving.traffic import make_road, make_scene
      >>> s = make_scene([0.0, 30.0, -10.0], [4.0, 4.0, 0.0], 0.0, [25.0, 22.0, 24.0],
      ...                [1, 1, 0])
      >>> ocp = jax.jit(assign)(observe(s, make_road(3)), task_arrays(Task.keep(1)), templates())
      >>> lat, lon = ocp.model.members[1:3]
      >>> int(lat.index), int(lon.index), float(lon.options[1].x_lead)  # LK, ACC at 30 m
      (0, 1, 30.0)
    """
    model = compose(t.ego, lateral(p, task, t), longitudinal(p, t, task), safety(p, t))
    return OCP(model, u_min=t.u_min, u_max=t.u_max, dt=t.dt, horizon=t.horizon)


def assign_target_lane(p: Perceived, task: TaskArrays, origin: Array, t: Templates) -> OCP:
    """:func:`assign` on what keeping the ``origin`` lane does not share: ``ego ⊕ lateral
    ⊕ safety`` with the slots of the vehicles in the origin lane masked, no longitudinal.

    The abort test of ``abort_only_for_target_lane`` checks a lane change on it (the host's
    ``AbortTest.target_lane_ocp``).
    """
    pv = safety(p, t)
    pv = dataclasses.replace(pv, active=pv.active & (lane_of(pv.y, p.lane_centers) != origin))
    model = compose(t.ego, lateral(p, task, t), pv)
    return OCP(model, u_min=t.u_min, u_max=t.u_max, dt=t.dt, horizon=t.horizon)


def assign_batch(p: Perceived, tasks: TaskArrays, t: Templates) -> Stacked:
    """:func:`assign` over a leading batch axis of ``p`` and ``tasks`` (one ``t`` for all).

    Returns:
      The B OCPs as one :class:`~mpcbuilder.solvers.batch.Stacked` (their one treedef
      and their leaves with a leading B axis: a primitive refuses a field with a batch
      axis, so the stacked tree itself is never built), which
      :class:`~mpcbuilder.solvers.batch.BatchSolver` steps as it is; ``stacked[i]`` is
      scene ``i``'s OCP. ``jax.jit(assign_batch)`` compiles once per batch size.
    """
    treedef = []

    def leaves(p1: Perceived, task1: TaskArrays) -> list[Array]:
        flat, tree = jax.tree.flatten(assign(p1, task1, t))
        treedef.append(tree)
        return flat

    out = jax.vmap(leaves)(p, tasks)
    return Stacked(treedef[-1], out)
