"""The JAX twin of :class:`planner.hurried.HurriedDriverPlanner`, for a closed loop in one program.

:func:`plan` is one call of the host's ``planner.plan(observation, feedback)`` (without
MPC Builder's menu) as a pure function of arrays: fixed shapes, no Python branch on a
value, so that it runs inside a ``lax.scan`` over an episode and under ``vmap`` over many.
Its settings (:class:`HurriedParams`) and its episode memory (:class:`HurriedMemory`) are
pytrees whose numbers are all leaves; only the number of lanes is structure (the shapes).
Floats follow JAX's default dtype (float32, float64 with ``jax_enable_x64``); commands and
statuses are the integer codes of :mod:`mpcbuilder.driving.closed_loop.codes`.

What is identical to the host: the five rules of :mod:`planner.hurried` in their order
(feedback read first, then ASSISTED -> repeat, finishing a manoeuvre, the blocked test,
the neighbour-lane comparison with impatience and cooldowns, the gap check with
recklessness), the memory updates after each decision, the ``info`` numbers
(``target_lane``, ``ignored_gap``, ``repeat``, ``gap_draws``, the target's gaps) and the
command set of the MPC methods (``speed_commands=False``: waiting is IDLE). The scene
comes in as :class:`~mpcbuilder.driving.batched.gaps.LaneGapArrays`, the host's
:func:`~mpcbuilder.driving.envs.gaps.lane_gaps` for every lane. What differs: no
rationale text, no menu, and the comparisons run in the arrays' float dtype (the host
compares float64), which can only matter for numbers within rounding of a threshold.

Randomness. The host draws ``self._rng.random()`` once per lane that passes rule 4's
speed test (its tie-break, LANE_LEFT before LANE_RIGHT) and then once per too-small gap
met in rule 5 (in the sorted order). :func:`plan` takes those draws as a ``(4,)`` array of
U[0, 1) numbers consumed in the same order: with ``n_q`` lanes qualifying, the ``j``-th
qualifying lane's tie-break is ``uniforms[j]`` and the ``i``-th recklessness draw is
``uniforms[n_q + i]``; the rest are unused. Fed the same numbers, host and twin decide
the same. :func:`plan_with_key` draws them from a PRNG key.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from mpcbuilder._pytree import pytree_dataclass
from mpcbuilder.driving.batched.gaps import LaneGapArrays
from mpcbuilder.driving.closed_loop.codes import (
    ASSISTED,
    IDLE,
    LANE_LEFT,
    LANE_RIGHT,
    REJECTED,
)
from planner.hurried import HurriedDriverPlanner

__all__ = [
    "GraphHurriedPlanner",
    "graph_planner",
    "N_UNIFORMS",
    "HurriedMemory",
    "HurriedParams",
    "hurried_params",
    "initial_memory",
    "plan",
    "plan_with_key",
]

Array = Any

#: Uniform draws one call can consume: two tie-breaks and two recklessness draws.
N_UNIFORMS = 4

_NO = -1  # "none" for the integer memory fields


def _float(value: Any) -> Array:
    return jnp.asarray(value, dtype=float)  # float32, float64 under x64


def _int(value: Any) -> Array:
    return jnp.asarray(value, dtype=jnp.int32)


@pytree_dataclass
class HurriedParams:
    """The settings of a :class:`~planner.hurried.HurriedDriverPlanner`, every one a leaf.

    Attributes (as the host constructor's arguments of the same names):
      recklessness: probability of asking for a lane change although the gap is too small.
      desired_speed: the speed the hurried driver wants [m/s].
      slow_margin: a leader slower than ``desired_speed - slow_margin`` is "slow" [m/s].
      look_ahead: a leader within this bumper gap can block [m].
      horizon: how far ahead the lane comparison looks [s].
      min_advantage: how much faster a lane must look to be worth a change [m/s].
      patience: blocked this long [s], the driver takes ``impatient_advantage``.
      impatient_advantage: the impatient driver's threshold [m/s].
      min_gap: bumper gap to leader and follower in the target lane deemed safe [m].
      retry_cooldown: a rejected target lane is not asked for again for this long [s].
      finish_timeout: stop waiting for an accepted lane change to finish after this [s].
    """

    recklessness: Array
    desired_speed: Array
    slow_margin: Array
    look_ahead: Array
    horizon: Array
    min_advantage: Array
    patience: Array
    impatient_advantage: Array
    min_gap: Array
    retry_cooldown: Array
    finish_timeout: Array


_PARAM_NAMES = (
    "recklessness",
    "desired_speed",
    "slow_margin",
    "look_ahead",
    "horizon",
    "min_advantage",
    "patience",
    "impatient_advantage",
    "min_gap",
    "retry_cooldown",
    "finish_timeout",
)


def hurried_params(planner: HurriedDriverPlanner) -> HurriedParams:
    """The settings of a host planner as a :class:`HurriedParams` (JAX's float dtype).

    Args:
      planner: the host planner; its seed is not copied (randomness comes in as numbers).

    Returns:
      The parameters.

    Raises:
      ValueError: the planner uses ``speed_commands`` (FASTER / SLOWER), which the twin
        does not have: it speaks the MPC methods' command set only.

    Example:
      >>> p = hurried_params(HurriedDriverPlanner(recklessness=0.25, patience=3.0))
      >>> float(p.recklessness), float(p.patience), p.min_gap.dtype.name
      (0.25, 3.0, 'float32')
    """
    if planner.speed_commands:
        raise ValueError(
            "the JAX hurried planner has the MPC methods' command set only "
            "(IDLE, LANE_LEFT, LANE_RIGHT): speed_commands must be False"
        )
    return HurriedParams(**{name: _float(getattr(planner, name)) for name in _PARAM_NAMES})


@pytree_dataclass
class HurriedMemory:
    """What the emulated driver remembers within an episode (the host's ``_Memory``).

    Attributes:
      last_command: code of the last lane change asked for, -1 for none.
      last_target: its target lane, -1 for none.
      rejection_read: a REJECTED report about it was already taken to heart.
      pending_target: an accepted lane change's target not reached yet, -1 for none.
      pending_since: when that lane change was asked for [s].
      blocked_since: since when the ego is blocked [s], NaN when it is not.
      cooldown: ``(L,)`` time until which each lane is not asked for again [s]
        (``-inf``: never rejected).
    """

    last_command: Array
    last_target: Array
    rejection_read: Array
    pending_target: Array
    pending_since: Array
    blocked_since: Array
    cooldown: Array


def initial_memory(n_lanes: int) -> HurriedMemory:
    """The memory at the start of an episode (the host's ``reset``).

    Args:
      n_lanes: lanes of the road (static: the shape of ``cooldown``).

    Returns:
      Nothing asked for, nothing pending, not blocked, no cooldown.

    Example:
      >>> m = initial_memory(3)
      >>> int(m.last_command), bool(jnp.isnan(m.blocked_since)), m.cooldown.tolist()
      (-1, True, [-inf, -inf, -inf])
    """
    return HurriedMemory(
        last_command=_int(_NO),
        last_target=_int(_NO),
        rejection_read=jnp.asarray(False),
        pending_target=_int(_NO),
        pending_since=_float(0.0),
        blocked_since=_float(jnp.nan),
        cooldown=jnp.full((n_lanes,), -jnp.inf, dtype=jnp.result_type(float)),
    )


def _expected_speed(p: HurriedParams, gaps: LaneGapArrays) -> Array:
    """``(L,)`` host ``_expected_speed``: leader speed plus room over the horizon, capped."""
    free = ~gaps.has_leader | (gaps.front >= p.look_ahead)
    room = jnp.maximum(0.0, gaps.front - 2 * p.min_gap)
    v = jnp.minimum(p.desired_speed, gaps.leader[:, 2] + room / p.horizon)
    return jnp.where(free, p.desired_speed, v)


def plan(
    params: HurriedParams,
    memory: HurriedMemory,
    gaps: LaneGapArrays,
    ego_y: Array,
    lane_centers: Array,
    ego_lane: Array,
    time: Array,
    fb_valid: Array,
    fb_command: Array,
    fb_status: Array,
    uniforms: Array,
) -> tuple[Array, dict[str, Array], HurriedMemory]:
    """One decision of the hurried driver: the host's ``plan(observation, feedback)``.

    Args:
      params: the settings (:func:`hurried_params`).
      memory: the episode memory (:func:`initial_memory` at the start).
      gaps: the ego's gaps in every lane (``L`` lanes).
      ego_y: the ego's lateral position [m].
      lane_centers: ``(L,)`` y of the lane centres [m].
      ego_lane: the lane whose centre is closest to the ego (``Observation.ego_lane``).
      time: the simulation time [s].
      fb_valid: False when there is no feedback (the host's ``feedback is None``).
      fb_command: the command code the feedback is about.
      fb_status: its status code (FEASIBLE, ASSISTED, REJECTED).
      uniforms: ``(4,)`` U[0, 1) draws, consumed as the module docstring says.

    Returns:
      ``(command, info, memory)``: the command code; ``info`` with ``target_lane`` (the
      ego lane when there is no lane change), ``ignored_gap``, ``repeat``, ``gap_draws``
      and ``front_gap`` / ``rear_gap`` of the chosen target lane (NaN where the host
      attaches none); and the updated memory.

    Example:
      A slow leader 10 m ahead in the middle lane, the left lane open, the right lane's
      follower too close: the driver goes left.

      >>> inf = jnp.inf
      >>> gaps = LaneGapArrays(
      ...     front=jnp.array([inf, 10.0, 20.0]), rear=jnp.array([inf, inf, 2.0]),
      ...     ttc=jnp.array([inf, 2.0, inf]),
      ...     leader=jnp.array([[0, 0, 0, 0], [15.0, 4, 20, 0], [25.0, 8, 20, 0]]),
      ...     follower=jnp.array([[0, 0, 0, 0], [0, 0, 0, 0], [-7.0, 8, 26, 0]]),
      ...     has_leader=jnp.array([False, True, True]),
      ...     has_follower=jnp.array([False, False, True]))
      >>> params = hurried_params(HurriedDriverPlanner(recklessness=0.0))
      >>> command, info, memory = plan(
      ...     params, initial_memory(3), gaps, 4.0, jnp.array([0.0, 4.0, 8.0]), 1, 0.0,
      ...     False, IDLE, 0, jnp.array([0.5, 0.5, 0.5, 0.5]))
      >>> int(command) == LANE_LEFT, int(info["target_lane"]), int(memory.pending_target)
      (True, 0, 0)
    """
    p, m = params, memory
    fdt = jnp.result_type(float)
    nan = jnp.asarray(jnp.nan, fdt)
    n_lanes = jnp.shape(lane_centers)[-1]
    lanes = jnp.arange(n_lanes)
    now = jnp.asarray(time, fdt)
    lane = _int(ego_lane)
    fb_valid = jnp.asarray(fb_valid, bool)
    fb_command, fb_status = _int(fb_command), _int(fb_status)
    u = jnp.asarray(uniforms, fdt)

    # _read_feedback: a REJECTED report about the last lane change is one lesson.
    about_last = fb_valid & (fb_command == m.last_command)
    learn = about_last & (fb_status == REJECTED) & ~m.rejection_read
    cooldown = jnp.where(learn & (lanes == m.last_target), now + p.retry_cooldown, m.cooldown)
    pending = jnp.where(learn, _NO, m.pending_target)
    rejection_read = m.rejection_read | learn

    # 1. Assisted: repeat the same lane change.
    repeat = about_last & (fb_status == ASSISTED)

    # 2. Finish what was started (pending is cleared only when this rule is reached).
    off_centre = jnp.abs(jnp.asarray(ego_y, fdt) - jnp.asarray(lane_centers, fdt)[lane])
    done = (pending != _NO) & (
        ((lane == pending) & (off_centre < 1.0)) | (now - m.pending_since > p.finish_timeout)
    )
    pending = jnp.where(~repeat & done, _NO, pending)
    finishing = ~repeat & ((off_centre > 1.0) | (pending != _NO))

    # 3. Blocked?
    lead_speed = jnp.where(gaps.has_leader[lane], gaps.leader[lane, 2], p.desired_speed)
    blocked = (gaps.front[lane] < p.look_ahead) & (lead_speed < p.desired_speed - p.slow_margin)
    free = ~repeat & ~finishing & ~blocked
    stuck = ~repeat & ~finishing & blocked  # rules 4 and 5 run

    # 4. A faster neighbour lane? (options: LANE_LEFT, LANE_RIGHT)
    blocked_since = jnp.where(stuck & jnp.isnan(m.blocked_since), now, m.blocked_since)
    blocked_since = jnp.where(free, nan, blocked_since)
    impatient = now - blocked_since >= p.patience
    need = jnp.where(impatient, p.impatient_advantage, p.min_advantage)
    v_lane = _expected_speed(p, gaps)
    v_here = v_lane[lane]
    target = lane + jnp.array([-1, 1], jnp.int32)
    on_road = (target >= 0) & (target < n_lanes)
    t = jnp.clip(target, 0, n_lanes - 1)
    v = v_lane[t]
    qualify = on_road & ~(cooldown[t] > now) & (v >= v_here + need)
    n_q = jnp.sum(qualify.astype(jnp.int32))
    tie = jnp.stack([u[0], jnp.where(qualify[0], u[1], u[0])])
    # sort by (-v, tie), stable: RIGHT goes first only when strictly ahead on that key
    right_first = ~qualify[0] | (
        qualify[1] & ((v[1] > v[0]) | ((v[1] == v[0]) & (tie[1] < tie[0])))
    )
    order = jnp.where(right_first, jnp.array([1, 0]), jnp.array([0, 1]))
    exists = jnp.stack([n_q >= 1, n_q >= 2])

    # 5. Gap check, sometimes skipped.
    is_open = jnp.minimum(gaps.front[t], gaps.rear[t]) >= p.min_gap
    open1, open2 = is_open[order[0]], is_open[order[1]]
    reckless1 = u[jnp.minimum(n_q, N_UNIFORMS - 1)] < p.recklessness
    reckless2 = u[jnp.minimum(n_q + 1, N_UNIFORMS - 1)] < p.recklessness
    take1 = exists[0] & (open1 | reckless1)
    take2 = ~take1 & exists[1] & (open2 | reckless2)
    draws = jnp.where(
        exists[0] & ~open1,
        1 + (~reckless1 & exists[1] & ~open2).astype(jnp.int32),
        0,
    )
    chosen = jnp.where(take1, order[0], order[1])
    change = stuck & (take1 | take2)
    ignored = change & jnp.where(take1, ~open1, ~open2)

    codes = jnp.array([LANE_LEFT, LANE_RIGHT], jnp.int32)
    command = jnp.where(repeat, fb_command, jnp.where(change, codes[chosen], IDLE))
    target_lane = jnp.where(repeat, m.last_target, jnp.where(change, t[chosen], lane))
    info = {
        "target_lane": target_lane,
        "ignored_gap": ignored,
        "repeat": repeat,
        "gap_draws": jnp.where(stuck, draws, 0).astype(jnp.int32),
        "front_gap": jnp.where(change, gaps.front[t[chosen]], nan).astype(fdt),
        "rear_gap": jnp.where(change, gaps.rear[t[chosen]], nan).astype(fdt),
    }

    # The host's plan() after _decide: remember a lane change; a new one restarts.
    lane_change = (command == LANE_LEFT) | (command == LANE_RIGHT)
    fresh = lane_change & ~repeat
    memory = HurriedMemory(
        last_command=jnp.where(lane_change, command, m.last_command),
        last_target=jnp.where(lane_change, target_lane, m.last_target),
        rejection_read=rejection_read & ~fresh,
        pending_target=jnp.where(fresh, target_lane, pending),
        pending_since=jnp.where(fresh, now, m.pending_since),
        blocked_since=jnp.where(fresh, nan, blocked_since),
        cooldown=cooldown,
    )
    return command, info, memory


def plan_with_key(
    params: HurriedParams,
    memory: HurriedMemory,
    gaps: LaneGapArrays,
    ego_y: Array,
    lane_centers: Array,
    ego_lane: Array,
    time: Array,
    fb_valid: Array,
    fb_command: Array,
    fb_status: Array,
    key: Array,
) -> tuple[Array, dict[str, Array], HurriedMemory]:
    """:func:`plan` with its uniforms drawn as ``jax.random.uniform(key, (4,))``.

    Example:
      >>> gaps = LaneGapArrays(*(jnp.full((3,), jnp.inf),) * 3, jnp.zeros((3, 4)),
      ...                      jnp.zeros((3, 4)), jnp.zeros(3, bool), jnp.zeros(3, bool))
      >>> command, info, _ = plan_with_key(
      ...     hurried_params(HurriedDriverPlanner()), initial_memory(3), gaps, 4.0,
      ...     jnp.array([0.0, 4.0, 8.0]), 1, 0.0, False, IDLE, 0, jax.random.key(0))
      >>> int(command) == IDLE, int(info["target_lane"])  # the road ahead is free
      (True, 1)
    """
    uniforms = jax.random.uniform(key, (N_UNIFORMS,), dtype=jnp.result_type(float))
    return plan(
        params,
        memory,
        gaps,
        ego_y,
        lane_centers,
        ego_lane,
        time,
        fb_valid,
        fb_command,
        fb_status,
        uniforms,
    )


@pytree_dataclass
class GraphHurriedPlanner:
    """The hurried driver as the in-graph loop's planner
    (:class:`mpcbuilder.driving.closed_loop.GraphPlanner`): its numbers are leaves, so a
    batch's planners may differ in them (a recklessness sweep) in one compilation.

    Example:
      >>> g = graph_planner(HurriedDriverPlanner(recklessness=1.0))
      >>> float(g.params.recklessness), int(g.initial_memory(3).last_command)
      (1.0, -1)
    """

    params: HurriedParams

    def initial_memory(self, n_lanes: int) -> HurriedMemory:
        """A fresh episode's memory."""
        return initial_memory(n_lanes)

    plan = staticmethod(plan_with_key)


def graph_planner(planner: HurriedDriverPlanner) -> GraphHurriedPlanner:
    """The in-graph twin of a host :class:`HurriedDriverPlanner` (its settings)."""
    return GraphHurriedPlanner(hurried_params(planner))
