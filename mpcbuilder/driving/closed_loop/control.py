"""One control step of MPC Builder (or of the direct baseline) for one episode, pure.

The assigner and composer are :func:`mpcbuilder.driving.batched.assign` (one superset
structure for every task), the switching is the library's own
:func:`~mpcbuilder.switch_step.switched_step` (the check, Algorithm 2 and the solve) or
:func:`~mpcbuilder.switch_step.direct_step`, the solver :func:`~mpcbuilder.solvers.mppi.mppi_step`:
nothing of the host builder is written twice. :class:`Controller` holds the numbers a
:class:`~mpcbuilder.driving.MPCBuilder` was configured with (templates, MPPI parameters,
the iOCP's ρ and options) as one pytree, and its settings (switcher or not, the lesser-evil
rule) as static fields.

Two schedules for a batch of episodes. :func:`solve` is one episode's step; under ``vmap``
the ``lax.switch`` of :func:`switched_step` becomes a selection, and every episode computes
the three solves (target, iOCP, previous) and keeps its own. :func:`solve_batch` uses the
superset structure instead: the target and the previous OCP have one structure, so the
episodes that solve either are one solve of the OCP each picked, vmapped over slices of
:data:`SAMPLES_PER_SLICE` samples (a batch-wide vmap leaves the cache); only the
episodes whose decision is the iOCP solve it, gathered in chunks of ``chunk`` episodes
(:func:`iocp_chunk`; a ``while_loop`` over as many chunks as there are such episodes: in
the paper's experiment at B = 31, 83 % of the steps had one or more, 1.56 on average).
With ``abort_solves_keep``, the abort test's plan for keeping the origin lane is one more
solve, scheduled alike: under :func:`solve` in every episode, under :func:`solve_batch`
only in those whose lane change in progress failed its check. Both give each episode
what :func:`switched_step` gives it: the same decision, the same OCP, the same solver
state and key.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from mpcbuilder._pytree import pytree_dataclass, static
from mpcbuilder.driving.batched import (
    Perceived,
    TaskArrays,
    Templates,
    assign,
    assign_target_lane,
    templates,
)
from mpcbuilder.driving.closed_loop.tasks import BuilderTasks, Outcome, TaskCode
from mpcbuilder.feasibility import check_feasibility
from mpcbuilder.solvers.mppi import MPPIState, mppi_step
from mpcbuilder.switch_step import (
    Mode,
    decide,
    direct_step,
    intermediate,
    iocp_weights,
    switched_step,
)
from mpcbuilder.trajectory import as_previous_inputs

__all__ = [
    "CPU_IOCP_CHUNK",
    "SAMPLES_PER_SLICE",
    "Controller",
    "controller",
    "initial_solver_state",
    "iocp_chunk",
    "slice_episodes",
    "solve",
    "solve_batch",
]

Array = Any


@pytree_dataclass
class Controller:
    """A :class:`~mpcbuilder.driving.MPCBuilder`'s configuration as one pytree.

    Attributes:
      templates: the assigner's and composer's settings
        (:func:`~mpcbuilder.driving.batched.templates`).
      params: the MPPI parameters.
      rho: the switcher's iOCP weights as its compiled step takes them (the pair, or a
        mapping with the options).
      n_max: the iOCP step limit.
      use_switcher, lesser_evil, self_iocp: the builder's switching settings (static;
        ``self_iocp`` True, False or ``"keep_lane"``).
      include_target_cost, abort_solves_keep: the builder's settings (static).
      abort_only_for_target_lane, idle_continues: the builder's settings of those names
        (static).
    """

    templates: Templates
    params: Any
    rho: Any
    n_max: Array
    use_switcher: bool = static(True)
    lesser_evil: bool = static(False)
    self_iocp: bool | str = static(True)
    include_target_cost: bool = static(False)
    abort_solves_keep: bool = static(False)
    abort_only_for_target_lane: bool = static(False)
    idle_continues: bool = static(False)


def controller(builder: Any) -> Controller:
    """The :class:`Controller` of a host :class:`~mpcbuilder.driving.MPCBuilder`.

    Raises:
      ValueError: the builder's solver is not MPPI with an explicit ``noise_std`` (the
        host step derives a default per OCP; the loop takes the builder's numbers as
        they are).
    """
    switcher = builder.switcher
    params = builder.solver.params
    if type(builder.solver).pure_step is not mppi_step:
        raise ValueError("the closed loop in JAX runs MPPI: give the builder an MPPI solver")
    if params.noise_std is None:
        raise ValueError("give the builder's MPPI an explicit noise_std (highway_builder does)")
    return Controller(
        templates=templates(builder.assigner, builder.composer),
        params=params,
        rho=switcher.weights,
        n_max=jnp.asarray(switcher.n_max, jnp.int32),
        use_switcher=builder.use_switcher,
        lesser_evil=switcher.lesser_evil,
        self_iocp=builder.self_iocp,
        include_target_cost=switcher.include_target_cost,
        abort_solves_keep=builder.abort_solves_keep,
        abort_only_for_target_lane=builder.abort_only_for_target_lane,
        idle_continues=builder.idle_continues,
    )


def _task(code: TaskCode) -> TaskArrays:
    return TaskArrays(code.lane, code.is_lane_change)


def initial_solver_state(c: Controller, key: Array) -> MPPIState:
    """:meth:`MPPI.init`'s state: a zero nominal, zero previous input, the episode's key."""
    n_u, horizon = c.templates.u_min.shape[-1], c.templates.horizon
    zeros = jnp.zeros((horizon, n_u), jnp.float32)
    return MPPIState(zeros, jnp.zeros((n_u,), jnp.float32), key, jnp.zeros((), jnp.int32))


def solve(
    c: Controller, p: Perceived, tasks: BuilderTasks, state: MPPIState
) -> tuple[Array, Outcome, MPPIState]:
    """The switcher's step for the episode's tasks, from the observation ``p``.

    Returns:
      ``(u, outcome, state)``: the input to apply, what :func:`~.tasks.advance` needs, and
      the solver's next state.
    """
    x0, prev, target = _ocps(c, p, tasks)
    if c.use_switcher:
        pending = _pending(tasks)
        out = switched_step(
            mppi_step,
            c.params,
            prev,
            target,
            c.rho,
            state,
            tasks.n_iocp,
            _n_max(c, tasks, pending),
            x0,
            pending,
            include_target_cost=c.include_target_cost,
            lesser_evil=c.lesser_evil,
            self_iocp=bool(c.self_iocp),
        )
    else:
        out = direct_step(mppi_step, c.params, target, state, x0)
    outcome = _outcome(c, p, tasks, state, x0, out.mode, out.feasibility)
    if c.abort_solves_keep:  # one episode: solved only when read (under vmap: always)
        back = jax.lax.cond(
            _may_abort(tasks, out.feasibility),
            lambda: _keep_solved(c, p, tasks, state),
            lambda: (outcome.back_feasible, outcome.back_excess),
        )
        outcome = outcome._replace(back_feasible=back[0], back_excess=back[1])
    return out.u, outcome, out.solver_state


def _pending(tasks: BuilderTasks) -> Array:
    """A switch is pending: the commanded task is not the one being executed."""
    return ~tasks.target.equals(tasks.task)


def _n_max(c: Controller, tasks: BuilderTasks, pending: Array) -> Array:
    """The iOCP limit of this step: 0 for a lane change being executed under
    ``self_iocp="keep_lane"`` (the host builder's ``assist_prev=False``)."""
    if c.self_iocp != "keep_lane":
        return c.n_max
    return jnp.where(pending | ~tasks.task.is_lane_change, c.n_max, 0)


def _x0(p: Perceived) -> dict:
    return dict(zip(("x", "y", "theta", "v"), p.ego.astype(jnp.float32), strict=True))


def _ocps(c: Controller, p: Perceived, tasks: BuilderTasks) -> tuple[dict, Any, Any]:
    return (
        _x0(p),
        assign(p, _task(tasks.task), c.templates),
        assign(p, _task(tasks.target), c.templates),
    )


def _outcome(c, p, tasks, state, x0, mode, feas) -> Outcome:
    """The switcher's outcome; with ``lesser_evil`` (and not ``abort_solves_keep``, whose
    plan :func:`_keep_solved` checks), the abort test's "keep the origin lane" checked with
    the lane change's inputs; with ``abort_only_for_target_lane``, the lane change checked
    on what keeping the origin lane does not share, with the same inputs."""
    back_ok, back_excess = jnp.ones((), bool), jnp.zeros((), jnp.float32)
    lateral_ok = jnp.zeros((), bool)
    if c.use_switcher and c.lesser_evil and not c.abort_solves_keep:
        back = check_feasibility(_keep_origin(c, p, tasks), x0, state.nominal, state.u_prev)
        back_ok, back_excess = back.feasible, back.excess
    if c.use_switcher and c.lesser_evil and c.abort_only_for_target_lane:
        alone = assign_target_lane(p, _task(tasks.task), tasks.task.origin, c.templates)
        lateral_ok = check_feasibility(alone, x0, state.nominal, state.u_prev).feasible
    return Outcome(mode, feas.feasible, feas.excess, back_ok, back_excess, lateral_ok)


def _keep_origin(c: Controller, p: Perceived, tasks: BuilderTasks) -> Any:
    return assign(p, TaskArrays(tasks.task.origin, jnp.zeros((), bool)), c.templates)


def _keep_solved(c: Controller, p: Perceived, tasks: BuilderTasks, state: MPPIState):
    """``abort_solves_keep``'s test: keeping the origin lane, solved once from ``state``
    (the step's own noise) and checked with that plan (the host's ``AbortTest.check``)."""
    x0, keep = _x0(p), _keep_origin(c, p, tasks)
    result, _ = mppi_step(c.params, keep, state, x0)
    back = check_feasibility(keep, x0, as_previous_inputs(result.nominal), state.u_prev)
    return back.feasible, back.excess


def _may_abort(tasks: BuilderTasks, feas: Any) -> Array:
    """The steps on which :func:`~.tasks.advance` may read the abort test: a lane change
    being executed failed its check (whether the ego is still in its origin lane is
    decided there; a superset costs a few solves, never a different decision)."""
    return ~_pending(tasks) & tasks.task.is_lane_change & ~feas.feasible


def solve_batch(
    c: Controller,
    p: Perceived,
    tasks: BuilderTasks,
    state: MPPIState,
    chunk: int | None = None,
) -> tuple[Array, Outcome, MPPIState]:
    """:func:`solve` for a batch (leading axis B on ``p``, ``tasks``, ``state``), with the
    iOCP solved only where it was decided (see the module docstring).

    Args:
      chunk: episodes per iOCP solve (static; None: :func:`iocp_chunk`); a step with
        ``n`` iOCP episodes runs ``ceil(n / chunk)`` of them.
    """
    if chunk is None:
        chunk = iocp_chunk(c.params.num_samples)
    if not c.use_switcher:
        return _sliced(lambda p, t, s: solve(c, p, t, s), (p, tasks, state), c.params.num_samples)

    def main(p, tasks, state):
        # the OCPs are built per episode (a primitive takes no batch axis)
        x0, prev, target = _ocps(c, p, tasks)
        pending = _pending(tasks)
        mode, _, feas = decide(
            prev,
            target,
            state,
            tasks.n_iocp,
            _n_max(c, tasks, pending),
            x0,
            pending,
            lesser_evil=c.lesser_evil,
            self_iocp=bool(c.self_iocp),
        )
        # the target and the previous OCP share the superset structure: solve the one picked
        picked = jax.tree.map(lambda a, b: jnp.where(mode == Mode.PREV, a, b), prev, target)
        result, new = mppi_step(c.params, picked, state, x0)
        return result.u, new, _outcome(c, p, tasks, state, x0, mode, feas), _may_abort(tasks, feas)

    u, new, outcome, may_abort = _sliced(main, (p, tasks, state), c.params.num_samples)

    def assisted(p, tasks, state):
        x0, prev, target = _ocps(c, p, tasks)
        weights = iocp_weights(c.rho, tasks.n_iocp)
        result, s = mppi_step(
            c.params, intermediate(prev, target, weights, c.include_target_cost), state, x0
        )
        return result.u, s

    args = (p, tasks, state)
    u, new = _gather(outcome.mode == Mode.IOCP, assisted, args, (u, new), chunk)
    if c.abort_solves_keep:
        back = (outcome.back_feasible, outcome.back_excess)
        back = _gather(may_abort, lambda *a: _keep_solved(c, *a), args, back, chunk)
        outcome = outcome._replace(back_feasible=back[0], back_excess=back[1])
    return u, outcome, new


#: Samples of one slice of the batch's main solve (``SAMPLES_PER_SLICE // K`` episodes).
#: Why: vmapped over the whole batch, every (B, K) row of the rollout is B * K floats, and
#: at B = 32, K = 1024 (128 kB a row, dozens of rows per stage) the stage's working set
#: leaves the core's L2 cache: the superset OCP's sample costs took 8.75 ms per episode
#: against 3.37 ms at B = 8 and 3.61 ms for one episode alone (one core of the 2-core AMD
#: CI machine class, median of 20). Slices of 8192 samples keep the per-episode cost.
SAMPLES_PER_SLICE = 8192


def slice_episodes(num_samples: int) -> int:
    """Episodes of ``num_samples`` samples each in one slice of :data:`SAMPLES_PER_SLICE`
    samples (at least one): the main solve's slice."""
    return max(1, SAMPLES_PER_SLICE // num_samples)


#: The iOCP chunk on a CPU. Why: on a core a chunk's episodes cost about what they would
#: cost one by one, so padding is waste, and a step has few iOCP episodes; but one episode
#: per iteration pays the loop's gathers and an unvectorised solve each time. Measured on
#: one core of the 2-core AMD CI machine class, B = 32, K = 1024, 1000-step episodes
#: (``python -m benchmarks.closed_loop_rate --batches 32 --schedules gather --chunk 1 2 8
#: --steps 1000 --cpus first``, then ``--chunk 2 3 4``): 5.03, 4.66 and 5.83 ms per
#: episode-step for chunks of 1, 2 and 8; 4.72, 4.75 and 5.32 for 2, 3 and 4.
CPU_IOCP_CHUNK = 2


def iocp_chunk(num_samples: int, backend: str | None = None) -> int:
    """The iOCP gather's default chunk: :data:`CPU_IOCP_CHUNK` on a CPU; on another backend
    (where a wider vmap is nearly free) as many episodes as fill one slice of the main
    solve, :func:`slice_episodes` (not measured: no GPU was at hand).

    Args:
      num_samples: MPPI's K.
      backend: ``"cpu"``, ``"gpu"``, ... (default: JAX's default backend).
    """
    if (backend or jax.default_backend()) == "cpu":
        return CPU_IOCP_CHUNK
    return slice_episodes(num_samples)


def _sliced(fn: Any, args: tuple, num_samples: int) -> Any:
    """``jax.vmap(fn)(*args)``, computed :func:`slice_episodes` episodes at a time (a
    ``lax.map`` over slices, each vmapped; the same per-episode function)."""
    return jax.lax.map(lambda a: fn(*a), args, batch_size=slice_episodes(num_samples))


def _gather(wanted: Array, fn: Any, args: tuple, out: Any, chunk: int) -> Any:
    """``out`` with ``fn(*args)[i]`` written at every ``i`` where ``wanted[i]``: ``fn``
    vmapped over chunks of ``chunk`` such episodes (a ``while_loop`` over as many chunks as
    there are; none when no episode wants it)."""
    size = wanted.shape[0]
    chunk = max(1, min(chunk, size))
    count = jnp.sum(wanted)
    # the wanted episodes first, padded so that the last chunk's slice stays in bounds
    order = jnp.argsort(~wanted, stable=True)
    order = jnp.concatenate([order, jnp.zeros((chunk,), order.dtype)])

    def body(carry):
        i, out = carry
        idx = jax.lax.dynamic_slice(order, (i * chunk,), (chunk,))
        got = jax.vmap(fn)(*jax.tree.map(lambda x: x[idx], args))
        dest = jnp.where(jnp.arange(chunk) + i * chunk < count, idx, size)  # padding: dropped
        out = jax.tree.map(lambda a, b: a.at[dest].set(b, mode="drop"), out, got)
        return i + 1, out

    return jax.lax.while_loop(lambda k: k[0] * chunk < count, body, (0, out))[1]
