"""The MPC Switcher's feasibility check (paper Section IV-D, eq. 15).

The previous optimal inputs ``û(k | t-1)`` are shifted by one step, rolled out from the
measured ``x(t)`` through the candidate OCP, and its constraints are checked at every step
``k ∈ {0, ..., N-2}`` (the shifted sequence's last input is only a repeat, so the paper
stops at ``N - 2``). ``k = 0`` is the current state itself: that is what catches a car
alongside in the target lane. Besides the flag, the check returns where it first failed
and by how much, which the planner feeds back to the LVLM.

:func:`check_feasibility` is compiled once per OCP structure (a bounded, counted
:class:`~mpcbuilder.jit_cache.StructureCache`, :data:`CACHE`), like the solvers' steps,
so changing numbers never recompiles; called inside a trace (the MPC Switcher calls it
inside the builder's ``jit``) it runs the pure :func:`feasibility` instead.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mpcbuilder._pytree import DTYPE, as_float, check_shape, has_tracer
from mpcbuilder.jit_cache import StructureCache
from mpcbuilder.ocp import OCP, shift
from mpcbuilder.ocp_checks import owner_of as _owner_of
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
      nonfinite: index into :func:`nonfinite_labels` of the first non-finite input of
        the check (a state of ``x(t)``, the previous inputs, ``u_prev``), ``-1`` if all
        are finite. Non-finite data is never feasible: NaN compares false with 0, so
        without this a NaN state would pass every constraint.
      excess: how infeasible: the sum over the checked steps and every constraint of the
        squared violation, ``sum max(0, g)^2 + max(0, |h| - h_tol)^2``; 0 when feasible,
        inf for non-finite data. Comparable between two OCPs whose constraints share
        units (the MPC Switcher's ``lesser_evil`` rule compares the target with
        ``O_prev`` by it); a violation that one OCP has and the other has not always
        adds to it.
    """

    feasible: Array
    step: Array
    index: Array
    amount: Array
    per_step: Array
    nonfinite: Array = -1
    excess: Array = 0.0

    def violation(self, ocp: OCP) -> Violation | None:
        """The structured reason, with constraint names, on the host (None if feasible).

        A non-finite input is reported as the violation of a ``finite[...]`` constraint of
        the primitive that owns the state (``kind="finiteness"``, amount NaN).
        """
        if bool(self.feasible):
            return None
        bad = int(self.nonfinite)
        if bad >= 0:
            label = nonfinite_labels(ocp)[bad]
            owner = _owner_of(ocp.model, label) if label in ocp.state_spec() else "input"
            return Violation(
                constraint=f"{owner}/finite[{label}]",
                primitive=owner,
                step=0,
                amount=float("nan"),
                kind="finiteness",
            )
        names = ocp.inequality_names() + ocp.equality_names()
        i = int(self.index)
        label = names[i]
        kind = "inequality" if i < len(ocp.inequality_names()) else "equality"
        # A composite's labels are "<primitive>/<constraint>"; a bare primitive's are not.
        owner = label.split("/", 1)[0] if "/" in label else ocp.model.name
        return Violation(
            constraint=label,
            primitive=owner,
            step=int(self.step),
            amount=float(self.amount),
            kind=kind,
        )


def nonfinite_labels(ocp: OCP) -> tuple[str, ...]:
    """What :attr:`Feasibility.nonfinite` indexes: the OCP's states, then the inputs."""
    return (*ocp.state_spec(), "previous_inputs", "u_prev")


def feasibility(
    ocp: OCP,
    x0: Mapping[str, Any],
    previous_inputs: Array,
    u_prev: Array | None = None,
    h_tol: float | Array = 1e-3,
) -> Feasibility:
    """The pure check behind :func:`check_feasibility` (for callers inside a trace)."""
    us = jnp.asarray(previous_inputs, DTYPE)
    u_prev_ = jnp.zeros_like(us[0]) if u_prev is None else jnp.asarray(u_prev, DTYPE)
    states = ocp.initial_state(x0)
    finite = [jnp.all(jnp.isfinite(v)) for v in states.values()]
    finite += [jnp.all(jnp.isfinite(us)), jnp.all(jnp.isfinite(u_prev_))]
    finite = jnp.stack(finite)
    all_finite = jnp.all(finite)
    nonfinite = jnp.where(all_finite, -1, jnp.argmin(finite))

    traj = ocp.rollout(states, shift(us), u_prev)
    viol = jnp.concatenate([traj.g, jnp.abs(traj.h) - h_tol], axis=1)  # (N+1, n_g+n_h)
    n_steps = viol.shape[0]
    if viol.shape[1] == 0:
        per_step = jnp.full((n_steps,), -jnp.inf, DTYPE)
        step = jnp.where(all_finite, -1, 0)
        amount = jnp.where(all_finite, 0.0, jnp.nan).astype(DTYPE)
        excess = jnp.where(all_finite, 0.0, jnp.inf).astype(DTYPE)
        return Feasibility(all_finite, step, jnp.asarray(-1), amount, per_step, nonfinite, excess)
    per_step = jnp.max(viol, axis=1)
    counted = jnp.arange(n_steps) <= ocp.horizon - 2
    # A NaN residual (from non-finite data, or a primitive's own NaN) is a violation too.
    bad = ((per_step > 0) | jnp.isnan(per_step)) & counted
    feasible = ~jnp.any(bad) & all_finite
    first_bad = jnp.where(jnp.any(bad), jnp.argmax(bad), 0)
    step = jnp.where(feasible, -1, first_bad)
    index = jnp.where(feasible | ~jnp.any(bad), -1, jnp.argmax(viol[jnp.maximum(step, 0)]))
    amount = jnp.where(feasible, 0.0, per_step[jnp.maximum(step, 0)])
    over = jnp.maximum(jnp.where(counted[:, None], viol, 0.0), 0.0)
    excess = jnp.sum(jnp.square(jnp.where(jnp.isnan(over), jnp.inf, over)))
    excess = jnp.where(all_finite, excess, jnp.inf)
    return Feasibility(feasible, step, index, amount, per_step, nonfinite, excess)


#: The compiled checks, one per OCP structure (``CACHE.compilations`` counts traces).
CACHE = StructureCache(feasibility, maxsize=64, name="check_feasibility")


def check_feasibility(
    ocp: OCP,
    x0: Mapping[str, Any],
    previous_inputs: Array,
    u_prev: Array | None = None,
    h_tol: float = 1e-3,
) -> Feasibility:
    """Check ``ocp`` with the shifted previous solution (eq. 15).

    Compiled once per OCP structure and cached (:data:`CACHE`); inside a trace (``jit``,
    the MPC Switcher) it is the pure :func:`feasibility`. Non-finite data (a NaN or inf
    state, previous input or ``u_prev``) is never feasible: it is reported as the
    violation (see :attr:`Feasibility.nonfinite`).

    Args:
      ocp: the candidate OCP (e.g. ``O_target``).
      x0: the measured state ``x(t)``.
      previous_inputs: ``û(· | t-1)``, shape ``(N, n_u)``, as returned by the solver at
        the previous step (unshifted; this function shifts it).
      u_prev: the input applied last (for rate terms at ``k = 0``), default zeros.
      h_tol: tolerance on equality constraints.

    Returns:
      A :class:`Feasibility`; ``.violation(ocp)`` names the failing constraint.

    Raises:
      TypeError: a value of ``x0`` or an input is not a number.
      ValueError: a value has the wrong shape (naming the state or argument).

    Example:
      >>> from mpcbuilder.primitives import KinematicBicycle, LaneKeep
      >>> ocp = OCP(KinematicBicycle() + LaneKeep(y_ref=0.0), horizon=5)
      >>> x0 = {"x": 0.0, "y": 0.0, "theta": 0.0, "v": 20.0}
      >>> bool(check_feasibility(ocp, x0, jnp.zeros((5, 2))).feasible)
      True
      >>> bad = check_feasibility(ocp, {**x0, "y": float("nan")}, jnp.zeros((5, 2)))
      >>> bad.violation(ocp).constraint
      'ego/finite[y]'
    """
    if has_tracer((ocp, x0, previous_inputs, u_prev, h_tol)):
        return feasibility(ocp, x0, previous_inputs, u_prev, h_tol)
    x0 = ocp.check_x0(x0, "check_feasibility", finite=False)
    previous_inputs = _host_array("previous_inputs", previous_inputs)
    check_shape("check_feasibility", "previous_inputs", previous_inputs, (ocp.horizon, ocp.n_u))
    if u_prev is None:
        u_prev = np.zeros((ocp.n_u,), np.float32)
    u_prev = _host_array("u_prev", u_prev)
    check_shape("check_feasibility", "u_prev", u_prev, (ocp.n_u,))
    return CACHE(ocp, x0, previous_inputs, u_prev, _host_array("h_tol", h_tol))


def _host_array(name: str, value: Any) -> Any:
    try:
        out = as_float(value)
    except (TypeError, ValueError) as e:
        raise TypeError(f"check_feasibility: {name} must be numbers, got {value!r}") from e
    if not isinstance(out, (np.ndarray, jax.Array)):
        raise TypeError(f"check_feasibility: {name} must be numbers, got {value!r}")
    return out
