"""The MPC Switcher's feasibility check (paper Section IV-D, eq. 15).

The previous optimal inputs ``û(k | t-1)`` are shifted by one step, rolled out from the
measured ``x(t)`` through the candidate OCP, and its constraints are checked at every step
``k ∈ {0, ..., N-2}`` (the shifted sequence's last input is only a repeat, so the paper
stops at ``N - 2``). ``k = 0`` is the current state itself: that is what catches a car
alongside in the target lane. Besides the flag, the check returns where it first failed
and by how much, which the planner feeds back to the LVLM.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import jax.numpy as jnp

from mpcbuilder._pytree import DTYPE
from mpcbuilder.ocp import OCP, shift
from mpcbuilder.primitive import Array
from mpcbuilder.report import Violation


class Feasibility(NamedTuple):
    """Result of :func:`check_feasibility` (arrays, so it can live inside ``jit``).

    Attributes:
      feasible: scalar bool.
      step: first violating horizon step (``-1`` if feasible).
      index: index into the concatenated ``[g, h]`` constraint vector of the worst
        violation at that step (``-1`` if feasible).
      amount: that violation (``g`` value, or ``|h| - h_tol``); 0 if feasible.
      per_step: ``(N + 1,)`` worst violation per step (``<= 0`` where satisfied);
        steps beyond ``N - 2`` are reported but not counted.
    """

    feasible: Array
    step: Array
    index: Array
    amount: Array
    per_step: Array

    def violation(self, ocp: OCP) -> Violation | None:
        """The structured reason, with constraint names, on the host (None if feasible)."""
        if bool(self.feasible):
            return None
        names = ocp.inequality_names() + ocp.equality_names()
        i = int(self.index)
        label = names[i]
        kind = "inequality" if i < len(ocp.inequality_names()) else "equality"
        return Violation(
            constraint=label,
            primitive=label.split("/", 1)[0],
            step=int(self.step),
            amount=float(self.amount),
            kind=kind,
        )


def check_feasibility(
    ocp: OCP,
    x0: Mapping[str, Any],
    previous_inputs: Array,
    u_prev: Array | None = None,
    h_tol: float = 1e-3,
) -> Feasibility:
    """Check ``ocp`` with the shifted previous solution (eq. 15).

    Args:
      ocp: the candidate OCP (e.g. ``O_target``).
      x0: the measured state ``x(t)``.
      previous_inputs: ``û(· | t-1)``, shape ``(N, n_u)``, as returned by the solver at
        the previous step (unshifted; this function shifts it).
      u_prev: the input applied last (for rate terms at ``k = 0``).
      h_tol: tolerance on equality constraints.

    Returns:
      A :class:`Feasibility`; ``.violation(ocp)`` names the failing constraint.
    """
    traj = ocp.rollout(x0, shift(jnp.asarray(previous_inputs, DTYPE)), u_prev)
    viol = jnp.concatenate([traj.g, jnp.abs(traj.h) - h_tol], axis=1)  # (N+1, n_g+n_h)
    n_steps = viol.shape[0]
    if viol.shape[1] == 0:
        per_step = jnp.full((n_steps,), -jnp.inf, DTYPE)
        false = jnp.asarray(False)
        return Feasibility(~false, jnp.asarray(-1), jnp.asarray(-1), jnp.zeros((), DTYPE), per_step)
    per_step = jnp.max(viol, axis=1)
    counted = jnp.arange(n_steps) <= ocp.horizon - 2
    bad = (per_step > 0) & counted
    feasible = ~jnp.any(bad)
    step = jnp.where(feasible, -1, jnp.argmax(bad))
    index = jnp.where(feasible, -1, jnp.argmax(viol[jnp.maximum(step, 0)]))
    amount = jnp.where(feasible, 0.0, per_step[jnp.maximum(step, 0)])
    return Feasibility(feasible, step, index, amount, per_step)
