"""MPC Builder's task bookkeeping as arrays: requests, Algorithm 2's outcome, aborts.

The host :class:`~mpcbuilder.driving.builder.MPCBuilder` keeps its tasks as Python objects
and branches on them; here the same rules are ``jnp.where`` selections on int32 codes, so
that B episodes in different tasks advance in one program. Each function is the host
method it names, rule for rule (``tests/closed_loop`` drives both on the same inputs):

* :func:`request` is :meth:`MPCBuilder.request` (a repeated lane change continues the one
  in progress; IDLE mid-manoeuvre becomes "keep the target lane", or with
  ``idle_continues`` continues it too; a lane off the road is
  refused; the pending switch asked for again keeps its iOCP count);
* :func:`advance` is :meth:`MPCBuilder._advance` (the switcher's mode applied to the task
  and the statistics) followed by the abort of a lane change that turned infeasible
  before the ego left its lane, and the completion of one that reached its lane.

Only what the loop reads is kept of the feedback: its command and status (the planner's
input), and whether there is one.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax.numpy as jnp

from mpcbuilder.driving.closed_loop.codes import (
    ASSISTED,
    FEASIBLE,
    IDLE,
    INFEASIBLE,
    REJECTED,
    lane_offset,
)
from mpcbuilder.driving.step_report import LANE_REACHED, BuilderStats
from mpcbuilder.switch_step import Mode

__all__ = ["STAT_NAMES", "BuilderTasks", "TaskCode", "advance", "initial_tasks", "request"]

Array = Any

#: The counters of :class:`~mpcbuilder.driving.step_report.BuilderStats`, in its order.
STAT_NAMES = tuple(f.name for f in dataclasses.fields(BuilderStats))


class TaskCode(NamedTuple):
    """A :class:`~mpcbuilder.driving.tasks.Task` as int32 codes."""

    command: Array  # a code of mpcbuilder.driving.closed_loop.codes
    lane: Array
    origin: Array

    @property
    def is_lane_change(self) -> Array:
        return self.command != IDLE

    def equals(self, other: TaskCode) -> Array:
        return (
            (self.command == other.command)
            & (self.lane == other.lane)
            & (self.origin == other.origin)
        )


def _keep(lane: Array) -> TaskCode:
    lane = jnp.asarray(lane, jnp.int32)
    return TaskCode(jnp.zeros_like(lane) + IDLE, lane, lane)


def _pick(flag: Array, a: Any, b: Any) -> Any:
    """``a`` where ``flag`` else ``b``, leaf by leaf (NamedTuples of arrays)."""
    return type(a)(*(jnp.where(flag, x, y) for x, y in zip(a, b, strict=True)))


class BuilderTasks(NamedTuple):
    """What :class:`MPCBuilder` carries besides the solver state (one episode).

    Attributes:
      task: the task being executed (``O_prev``).
      target: the commanded task (equal to ``task`` unless a switch is pending).
      last_command: the last command requested (code).
      n_iocp: Algorithm 2's consecutive iOCP count.
      has_feedback, feedback_command, feedback_status: the feedback for the planner
        (``builder.feedback()``; ``has_feedback`` False is None).
      stats: ``(len(STAT_NAMES),)`` int32 counters, :class:`BuilderStats` in order.
    """

    task: TaskCode
    target: TaskCode
    last_command: Array
    n_iocp: Array
    has_feedback: Array
    feedback_command: Array
    feedback_status: Array
    stats: Array


def initial_tasks(ego_lane: Array) -> BuilderTasks:
    """:meth:`MPCBuilder.reset`: keep the ego's lane, last command IDLE, no feedback."""
    keep = _keep(ego_lane)
    zero = jnp.zeros((), jnp.int32)
    return BuilderTasks(
        keep,
        keep,
        zero + IDLE,
        zero,
        jnp.zeros((), bool),
        zero,
        zero,
        jnp.zeros((len(STAT_NAMES),), jnp.int32),
    )


def _count(stats: Array, name: str, flag: Array) -> Array:
    return stats.at[STAT_NAMES.index(name)].add(jnp.asarray(flag, jnp.int32))


def in_progress(tasks: BuilderTasks, ego_y: Array, lane_centers: Array) -> Array:
    """:meth:`MPCBuilder.lane_change_in_progress`: a lane change not within
    ``LANE_REACHED`` of its lane's centre yet."""
    task = tasks.task
    return task.is_lane_change & (jnp.abs(ego_y - lane_centers[task.lane]) >= LANE_REACHED)


def continues(
    tasks: BuilderTasks,
    command: Array,
    ego_y: Array,
    lane_centers: Array,
    idle_continues: bool = False,
) -> Array:
    """:meth:`MPCBuilder.continues`: ``command`` repeats the lane change in progress, or
    is IDLE with ``idle_continues`` (static)."""
    repeat = command == tasks.task.command
    if idle_continues:
        repeat = repeat | (command == IDLE)
    return repeat & in_progress(tasks, ego_y, lane_centers)


def _retarget(tasks: BuilderTasks, task: TaskCode) -> BuilderTasks:
    new = ~task.equals(tasks.target)
    return tasks._replace(target=task, n_iocp=jnp.where(new, 0, tasks.n_iocp))


def request(
    tasks: BuilderTasks,
    command: Array,
    ego_y: Array,
    lane_centers: Array,
    idle_continues: bool = False,
) -> BuilderTasks:
    """:meth:`MPCBuilder.request`: a new command from the planner.

    Args:
      tasks: the builder's tasks.
      command: the command's code (IDLE, LANE_LEFT, LANE_RIGHT).
      ego_y: the ego's lateral position in the observation the command was given for.
      lane_centers: ``(L,)`` the road's lane centres.
      idle_continues: the builder's setting of that name (static).
    """
    current = tasks.task
    n_lanes = lane_centers.shape[-1]
    stats = tasks.stats
    going_on = continues(tasks, command, ego_y, lane_centers, idle_continues)
    changing = command != IDLE
    idle_mid = ~changing & in_progress(tasks, ego_y, lane_centers)
    stats = _count(stats, "idle_in_lane_change", idle_mid)
    lane = current.lane + lane_offset(command)
    refused = ~going_on & changing & ((lane < 0) | (lane >= n_lanes))
    resolved = _pick(changing, TaskCode(command, lane, current.lane), _keep(current.lane))
    asked_again = resolved.equals(tasks.target) & ~resolved.equals(current)
    fresh = ~going_on & ~refused & ~asked_again
    stats = _count(stats, "lane_change_requests", (refused | fresh) & changing)
    stats = _count(stats, "refused", refused)
    # continue / refused: back on the current task; a fresh task: retarget to it
    keep_current = going_on | refused
    out = tasks._replace(last_command=jnp.asarray(command, jnp.int32), stats=stats)
    out = _pick_tasks(keep_current, _retarget(out, current), out)
    out = _pick_tasks(fresh, _retarget(out, resolved), out)
    return out._replace(
        has_feedback=jnp.where(refused, True, jnp.where(fresh, False, out.has_feedback)),
        feedback_command=jnp.where(refused, command, out.feedback_command),
        feedback_status=jnp.where(refused, REJECTED, out.feedback_status),
    )


def _pick_tasks(flag: Array, a: BuilderTasks, b: BuilderTasks) -> BuilderTasks:
    return BuilderTasks(
        _pick(flag, a.task, b.task),
        _pick(flag, a.target, b.target),
        *(jnp.where(flag, x, y) for x, y in zip(a[2:], b[2:], strict=True)),
    )


class Outcome(NamedTuple):
    """What one switcher step gave (one episode): see :func:`advance`."""

    mode: Array  # Mode code
    feasible: Array  # the target (O_prev when no switch was pending) passed the check
    excess: Array  # its Feasibility.excess
    back_feasible: Array  # keeping the origin lane passed the same check (abort test)
    back_excess: Array
    # the lane change passed on what keeping its origin lane does not share (its lateral
    # primitive, the vehicles outside the origin lane: abort_only_for_target_lane)
    lateral_feasible: Array = False


def advance(
    tasks: BuilderTasks,
    out: Outcome,
    ego_y: Array,
    ego_lane: Array,
    lane_centers: Array,
    *,
    use_switcher: bool = True,
    lesser_evil: bool = False,
) -> tuple[BuilderTasks, Array]:
    """Apply a switcher step to the tasks: :meth:`MPCBuilder.step` after the solve.

    Args:
      tasks: the tasks the step was solved for.
      out: the switcher's outcome (``mode``, the target's check; with ``lesser_evil``,
        the check of keeping the origin lane, for the abort).
      ego_y, ego_lane: the ego's lateral position and closest lane in the observation the
        step was solved from.
      lane_centers: ``(L,)``.
      use_switcher, lesser_evil: the builder's settings (static).

    Returns:
      ``(tasks, status)`` with the status code the host's StepReport gives.
    """
    task, target, stats = tasks.task, tasks.target, tasks.stats
    switching = ~target.equals(task)
    mode = out.mode
    taken, assisting, rejecting = mode == Mode.TARGET, mode == Mode.IOCP, mode == Mode.PREV
    n_next = jnp.where(assisting, tasks.n_iocp + 1, 0)
    lesser = jnp.asarray(lesser_evil and use_switcher) & taken & ~out.feasible
    switch_lc = switching & target.is_lane_change
    stats = _count(stats, "lesser_evil", taken & switch_lc & lesser)
    stats = _count(stats, "assisted", taken & switch_lc & ~lesser & (tasks.n_iocp > 0))
    stats = _count(stats, "accepted_directly", taken & switch_lc & ~lesser & (tasks.n_iocp == 0))
    stats = _count(stats, "rejected", rejecting & switch_lc)
    own = switching & (target.command == tasks.last_command)
    fb_taken = taken & (own | ~tasks.has_feedback)
    fb_set = fb_taken | (switching & (assisting | rejecting))
    fb_status = jnp.where(taken, FEASIBLE, jnp.where(assisting, ASSISTED, REJECTED))
    has_fb = tasks.has_feedback | fb_set
    fb_command = jnp.where(fb_set, target.command, tasks.feedback_command)
    fb_status = jnp.where(fb_set, fb_status, tasks.feedback_status)
    task = _pick(taken, target, task)
    target = _pick(rejecting, task, target)
    # Mode.PREV is a rejection only with a switch pending; else the task solved as it is
    solved_as_is = jnp.where(switching, REJECTED, INFEASIBLE)
    status = jnp.where(taken, FEASIBLE, jnp.where(assisting, ASSISTED, solved_as_is))
    # the abort of a lane change that turned infeasible before the ego left its lane
    executing = (
        jnp.asarray(use_switcher)
        & task.is_lane_change
        & target.equals(task)
        & (ego_lane == task.origin)
    )
    failing = ~out.feasible & ~switching & executing
    if lesser_evil and use_switcher:
        # declined: going back is no better, or the lane change fails only on what keeping
        # the lane shares (abort_only_for_target_lane; False otherwise)
        worse = (~out.back_feasible & (out.back_excess >= out.excess)) | out.lateral_feasible
    else:
        worse = jnp.zeros((), bool)
    stats = _count(stats, "abort_declined", failing & worse)
    abort = failing & ~worse
    stats = _count(stats, "aborted", abort)
    fb_command = jnp.where(abort, task.command, fb_command)
    fb_status = jnp.where(abort, REJECTED, fb_status)
    has_fb = has_fb | abort
    back = _keep(task.origin)
    task, target = _pick(abort, back, task), _pick(abort, back, target)
    n_next = jnp.where(abort, 0, n_next)
    # completion: the lane change reached its lane (in the observation solved from)
    reached = task.is_lane_change & (jnp.abs(ego_y - lane_centers[task.lane]) < LANE_REACHED)
    stats = _count(stats, "completed", reached)
    done = _keep(task.lane)
    task, target = _pick(reached, done, task), _pick(reached, done, target)
    new = BuilderTasks(
        task, target, tasks.last_command, n_next, has_fb, fb_command, fb_status, stats
    )
    return new, status
