"""Algorithm 2 as pure functions: the decision (:func:`switch`) and one fused control step
(:func:`switched_step`: the feasibility check, the decision and the chosen solve in one
program, the three solves being the branches of a ``lax.switch`` of which one executes),
and the baseline's step without a switcher (:func:`direct_step`). The object that keeps
the iOCP count around them is :class:`mpcbuilder.switcher.Switcher`.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from mpcbuilder._pytree import DTYPE, one_vector
from mpcbuilder.feasibility import Feasibility, check_feasibility
from mpcbuilder.iocp import PREV, iocp
from mpcbuilder.ocp import OCP
from mpcbuilder.primitive import Array, State


class Mode(enum.IntEnum):
    """Which OCP the switcher solved."""

    TARGET = 0  # the commanded OCP (feasible)
    IOCP = 1  # the intermediate OCP (assisting the switch)
    PREV = 2  # the previous OCP (the switch was rejected)


def switch(feasible: Any, n_iocp: Any, n_max: Any, lesser: Any = False) -> tuple[Any, Any]:
    """Algorithm 2's decision. Works on Python values and on traced arrays.

    Args:
      feasible: the target passed the check.
      n_iocp, n_max: consecutive iOCP count and its limit.
      lesser: the target, though infeasible, is the lesser evil (``O_prev`` is infeasible
        too, and no less so): it is taken as if feasible. False is Algorithm 2.

    Returns:
      ``(mode, n_iocp_next)``; ``mode == Mode.PREV`` means the command is rejected.
    """
    take = jnp.logical_or(feasible, lesser)
    mode = jnp.where(take, Mode.TARGET, jnp.where(n_iocp < n_max, Mode.IOCP, Mode.PREV))
    return mode, jnp.where(mode == Mode.IOCP, n_iocp + 1, 0)


#: Reads what a caller wants to see of the solved OCP's predicted states (see :class:`Switcher`).
Readout = Callable[[State], Any]


def prev_view(states: State) -> dict[str, Array]:
    """An iOCP's states as ``O_prev`` names them (its ``A/`` copy, prefix removed)."""
    n = len(PREV)
    return {k[n:]: v for k, v in states.items() if k.startswith(PREV)}


class SwitchedStep(NamedTuple):
    """Outputs of one fused switcher step (device arrays).

    ``path`` is the readout of the solved OCP's predicted states (None without one);
    ``ess`` the solver's effective sample size (NaN for a solver without one).
    """

    u: Array
    mode: Array
    n_iocp: Array
    feasibility: Feasibility
    path: Any
    cost: Array
    ess: Array
    solver_state: Any


def _ess(result: Any) -> Array:
    """The result's effective sample size; NaN for a solver that has none (shooting)."""
    ess = getattr(result, "ess", None)
    return jnp.full((), jnp.nan, DTYPE) if ess is None else ess


SolverStep = Callable[[Any, OCP, Any, Mapping[str, Any]], tuple[Any, Any]]


def _identity(states: State) -> State:
    return states


def decide(
    prev: OCP,
    target: OCP,
    solver_state: Any,
    n_iocp: Array,
    n_max: Array,
    x0: Mapping[str, Any],
    pending: Any = True,
    *,
    lesser_evil: bool = False,
    self_iocp: bool = True,
) -> tuple[Array, Array, Feasibility]:
    """The feasibility check of ``target`` (eq. 15) and Algorithm 2's decision (pure).

    The first half of :func:`switched_step` (see it for the arguments), for callers that
    schedule the solves themselves (a batch of episodes solving only the iOCPs some of
    them need: :mod:`mpcbuilder.driving.closed_loop`).

    Returns:
      ``(mode, n_iocp_next, feasibility of target)``.
    """
    feas = check_feasibility(target, x0, solver_state.nominal, solver_state.u_prev)
    lesser = False
    if lesser_evil:
        prev_feas = check_feasibility(prev, x0, solver_state.nominal, solver_state.u_prev)
        lesser = pending & ~prev_feas.feasible & (feas.excess <= prev_feas.excess)
    if not self_iocp:  # with no switch pending, an infeasible O_prev is solved as itself
        n_max = jnp.where(pending, n_max, 0)
    mode, n_next = switch(feas.feasible, n_iocp, n_max, lesser)
    return mode, n_next, feas


def iocp_weights(rho: Array | Mapping[str, Array], n_iocp: Array) -> tuple[Array, tuple]:
    """``(rho, (margin, guard))`` of the iOCP solved at count ``n_iocp`` from the
    switcher's weights (the pair, or a mapping: see :func:`switched_step`)."""
    weights = dict(rho) if isinstance(rho, Mapping) else {"rho": rho}
    rho = weights["rho"]
    if "growth" in weights:  # a growing penalty: rho_k = rho * growth ** n_iocp
        rho = rho * weights["growth"] ** n_iocp.astype(rho.dtype)
    return rho, (weights.get("margin"), weights.get("guard"))


def intermediate(prev: OCP, target: OCP, weights: tuple, include_target_cost: bool = False) -> OCP:
    """The iOCP the switcher solves, from :func:`iocp_weights`' output."""
    (rho_g, rho_h), (margin, guard) = weights[0], weights[1]
    return iocp(prev, target, rho_g, rho_h, include_target_cost, margin, guard)


def switched_step(
    solver_step: SolverStep,
    params: Any,
    prev: OCP,
    target: OCP,
    rho: Array | Mapping[str, Array],
    solver_state: Any,
    n_iocp: Array,
    n_max: Array,
    x0: Mapping[str, Any],
    pending: Any = True,
    *,
    readout: Readout | None = None,
    include_target_cost: bool = False,
    lesser_evil: bool = False,
    self_iocp: bool = True,
) -> SwitchedStep:
    """Feasibility check of ``target``, Algorithm 2, and the chosen solve (pure).

    Args:
      solver_step: a pure ``(params, ocp, state, x0) -> (result, state)`` solver step whose
        result has ``u``, ``trajectory`` and ``cost`` (e.g. :func:`mppi_step`).
      params: the solver's parameters.
      prev, target: ``O_prev`` and ``O_task``, both built from the current observation.
      rho: ``(rho_g, rho_h)`` of the iOCP, or a mapping with ``"rho"`` (that pair) and
        optionally ``"growth"`` (the iOCP solved at count ``n_iocp`` uses
        ``rho * growth ** n_iocp``), ``"margin"`` (the iOCP penalises
        ``max(0, g_B + margin)``: it aims that far inside the target's feasible set) and
        ``"guard"`` (the iOCP's ``rho_prev``: ``O_prev``'s own violations as a cost).
        Which keys are present is structure; their numbers are traced.
      solver_state: carries the previous optimal inputs used by the feasibility check.
      n_iocp, n_max: consecutive iOCP count and its limit.
      x0: measured state.
      pending: a switch is pending (``target`` is not ``O_prev``; traced). Only the
        lesser-evil rule and ``self_iocp=False`` read it.
      readout: maps the solved OCP's predicted states to ``path`` (for the iOCP, the
        states of its ``O_prev`` copy, :func:`prev_view`); its output must have one
        structure for all three OCPs. None: ``path`` is None.
      include_target_cost: the iOCP adds ``J_B`` (see :func:`~mpcbuilder.iocp.iocp`).
      lesser_evil: also check ``O_prev``; while a switch is pending, an infeasible
        target is taken at once when ``O_prev`` is infeasible too and the target's
        :attr:`~mpcbuilder.feasibility.Feasibility.excess` is no larger (beyond
        Algorithm 2, which keeps solving the iOCP, whose cost is ``O_prev``'s, from a
        state that ``O_prev`` cannot keep safe either). With no switch pending,
        Algorithm 2 is unchanged.
      self_iocp: True (Algorithm 2): with no switch pending, an ``O_prev`` that turned
        infeasible is assisted by ``iOCP(O_prev, O_prev)`` for up to ``n_max`` steps.
        False: it is solved as itself at once (mode ``PREV``), as a baseline without a
        switcher would solve it; switches are assisted as before.
    """
    mode, n_next, feas = decide(
        prev,
        target,
        solver_state,
        n_iocp,
        n_max,
        x0,
        pending,
        lesser_evil=lesser_evil,
        self_iocp=self_iocp,
    )
    # The branches rebuild their numbers from one vector: a branch's closed-over arrays
    # are operands of XLA's conditional, each materialised on its own (see _pytree.one_vector).
    # The iOCP is built inside its branch, from the same numbers as the other two.
    weights = iocp_weights(rho, n_iocp)
    numbers, unravel = one_vector((params, prev, target, weights, x0))
    candidates = (
        (lambda prev, target, w: target, _identity),
        (lambda prev, target, w: intermediate(prev, target, w, include_target_cost), prev_view),
        (lambda prev, target, w: prev, _identity),
    )

    def branch(make_ocp, view):
        def run():
            p, prev_, target_, rho_, x = unravel(numbers)
            result, state = solver_step(p, make_ocp(prev_, target_, rho_), solver_state, x)
            path = None if readout is None else readout(view(result.trajectory.states))
            return result.u, path, result.cost, _ess(result), state

        return run

    u, path, cost, ess, state = jax.lax.switch(mode, [branch(*c) for c in candidates])
    return SwitchedStep(u, mode, n_next, feas, path, cost, ess, state)


def direct_step(
    solver_step: SolverStep,
    params: Any,
    target: OCP,
    solver_state: Any,
    x0: Mapping[str, Any],
    *,
    readout: Readout | None = None,
) -> SwitchedStep:
    """Solve ``target`` with no check and no iOCP (the LVLM2MPC baseline), same outputs.

    The feasibility check is still computed, for the record only: nothing depends on it.
    """
    feas = check_feasibility(target, x0, solver_state.nominal, solver_state.u_prev)
    result, state = solver_step(params, target, solver_state, x0)
    path = None if readout is None else readout(result.trajectory.states)
    zero = jnp.zeros((), jnp.int32)
    return SwitchedStep(result.u, zero, zero, feas, path, result.cost, _ess(result), state)
