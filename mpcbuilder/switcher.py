"""The MPC Switcher (paper Algorithm 2), fused with the feasibility check and the solve.

Algorithm 2, per control step, for the commanded OCP ``O_task`` and the previous ``O_prev``:

1. if ``O_task`` is feasible (eq. 15): solve it, it becomes ``O_prev``, ``n_iOCP = 0``;
2. else if ``n_iOCP < n_max``: solve ``iOCP(O_prev, O_task)``, ``n_iOCP += 1``;
3. else: solve ``O_prev``, ``n_iOCP = 0``, the command is rejected.

:class:`Switcher` is the public object: it works on any two OCPs of one input space (no
lanes, no commands) and keeps the iOCP count. Underneath (:mod:`mpcbuilder.switch_step`),
:func:`switch` is the decision as a pure function and :func:`switched_step` runs the
feasibility check, the decision and the chosen solve in one compiled program (the three
solves are the branches of a ``lax.switch``, of which only one executes), so a control step
has one dispatch and no host round-trip between check and solve.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from mpcbuilder._pytree import as_float
from mpcbuilder.feasibility import Feasibility
from mpcbuilder.jit_cache import StructureCache
from mpcbuilder.ocp import OCP
from mpcbuilder.report import Violation
from mpcbuilder.switch_step import (  # noqa: F401  (re-exported: the pure step and its parts)
    Mode,
    Readout,
    SolverStep,
    SwitchedStep,
    direct_step,
    prev_view,
    switch,
    switched_step,
)


# ----- the public object -------------------------------------------------------------------
class SwitcherState(NamedTuple):
    """What a :class:`Switcher` carries between control steps.

    Attributes:
      solver: the solver's state (its nominal input sequence is what eq. 15 checks).
      n_iocp: Algorithm 2's consecutive iOCP count ``n_iOCP`` (a host int).
    """

    solver: Any
    n_iocp: int = 0


class SwitchResult(NamedTuple):
    """What one :meth:`Switcher.step` did.

    Attributes:
      u: the input to apply now (NumPy).
      mode: which OCP was solved: ``Mode.TARGET``, ``Mode.IOCP`` or ``Mode.PREV``.
      switching: a switch was pending this step (a target other than ``prev`` was given).
      accepted: the switch completed: the target was feasible and solved; from the next
        step on it is the caller's ``prev``.
      rejected: the switch was given up after ``n_max`` iOCP steps; ``prev`` was solved and
        stays ``prev``: drop the target (pass None) or ask again later.
      iocp_steps: iOCP steps of this switch so far, this one included; on acceptance or
        rejection, how many it took (the state's count is then back at 0).
      feasible: the target (``prev`` when no switch was pending) passed the check.
      lesser_evil: the target was taken although infeasible, because ``prev`` was more so
        (only with ``Switcher(lesser_evil=True)``).
      violation: the structured reason it did not (None when feasible).
      feasibility: the check's arrays.
      path: the readout of the solved OCP's prediction (None without a readout).
      cost: the solver's cost of its new nominal sequence (device scalar).
      ess: the solver's effective sample size this step (MPPI: 1 when all the weight is
        on one sample; NaN for a solver without one; device scalar).
    """

    u: np.ndarray
    mode: Mode
    switching: bool
    accepted: bool
    rejected: bool
    iocp_steps: int
    feasible: bool
    lesser_evil: bool
    violation: Violation | None
    feasibility: Feasibility
    path: Any
    cost: Any
    ess: Any


_SHARED: dict[tuple[Any, ...], StructureCache] = {}


def _step_cache(
    solve: SolverStep,
    direct: bool,
    readout: Readout | None,
    size: int,
    shared: bool,
    include_target_cost: bool = False,
    lesser_evil: bool = False,
) -> StructureCache:
    # self_iocp is not compiled in: the host sets the step's iOCP limit (0 when prev is
    # not to be assisted), so switchers that differ only in it share their programs
    key = (solve, direct, readout, include_target_cost, lesser_evil)
    if shared and key in _SHARED:
        return _SHARED[key]
    if direct:
        fn = functools.partial(direct_step, solve, readout=readout)
    else:
        fn = functools.partial(
            switched_step,
            solve,
            readout=readout,
            include_target_cost=include_target_cost,
            lesser_evil=lesser_evil,
        )
    cache = StructureCache(fn, maxsize=size, name="switcher_step")
    if shared:
        _SHARED[key] = cache
    return cache


class Switcher:
    """Algorithm 2 on any two OCPs of yours: check the target, assist it, or reject it.

    Each :meth:`step` checks the target OCP with the shifted previous solution (eq. 15)
    and solves the target when it is feasible, else ``iOCP(prev, target)`` while fewer
    than ``n_max`` iOCP steps ran in a row, else ``prev`` (the switch is rejected). The
    check, the decision and the chosen solve are one compiled program per structure: one
    dispatch and one host transfer per control step. The object keeps the count; the
    caller keeps the OCPs, and builds both from the current numbers every step (an
    ``O_prev`` kept from an earlier step carries stale numbers: obstacle positions,
    references). After ``result.accepted`` the target is the new ``prev``; after
    ``result.rejected`` the object is back on ``prev``, and the caller is told so.

    Args:
      solver: ``MPPI`` or ``Shooting`` (any object with ``params``, ``init`` and a pure
        ``pure_step``); its result must carry a predicted trajectory and cost (MPPI:
        ``predict=True``) when ``readout`` is given.
      n_max: iOCP steps before a switch is rejected (paper: 50); 0 rejects at once.
      rho: ``(rho_g, rho_h)`` of the iOCP penalty.
      rho_growth: None (default, the paper's constant ρ) or a factor: the ``n``-th
        consecutive iOCP step of a switch (from 0) uses ``rho * rho_growth ** n``, so the
        pull towards the target's feasible set strengthens while the switch is pending.
      iocp_margin: None (default, Algorithm 1) or a distance in the constraints' units:
        the iOCP penalises ``max(0, g_B + margin)`` instead of ``max(0, g_B)``. The
        quadratic penalty's pull vanishes at the boundary, so without a margin the last
        metre of a gap opens slowly; with one the iOCP aims past it.
      iocp_guard: None (default, Algorithm 1) or a weight: the iOCP's cost also gains
        ``O_prev``'s own constraint violations times it (:func:`~mpcbuilder.iocp.iocp`'s
        ``rho_prev``). A sampling solver only penalises constraints, so without it the
        target's penalty can outweigh the constraints the iOCP keeps.
      include_target_cost: the iOCP also minimises ``J_B`` (the paper's prose; Algorithm 1
        has only ``J_A``); see :func:`~mpcbuilder.iocp.iocp`.
      lesser_evil: False (default, Algorithm 2) or True: when the target is infeasible,
        ``prev`` is checked too, and the target is taken at once if ``prev`` is infeasible
        and the target's :attr:`~mpcbuilder.feasibility.Feasibility.excess` is no larger
        (their constraints must share units). Algorithm 2 would keep solving the iOCP,
        whose cost is ``prev``'s, from a state that ``prev`` itself cannot keep safe.
        With no switch pending it changes nothing.
      self_iocp: True (default, Algorithm 2): with no switch pending, a ``prev`` that
        turned infeasible is assisted by ``iOCP(prev, prev)`` for up to ``n_max`` steps,
        then solved as itself (``Mode.PREV``). False: it is solved as itself at once
        (``Mode.PREV`` on every such step); the iOCP then only ever assists a switch.
        ``iOCP(prev, prev)`` is ``prev`` with a second, quadratic penalty (weight ρ) on
        its own constraints, on top of the one the solver already applies, so False
        changes how hard an infeasible ``prev`` is pushed back, not what it keeps.
      readout: maps the solved OCP's predicted states to ``result.path`` (for the iOCP,
        its copy of ``O_prev``'s states, under ``O_prev``'s names); it must give one
        structure for all three OCPs. None (default): no path.
      direct: solve the target as it is, no iOCP, never reject (a baseline without the
        switcher); the check is still reported.
      cache_size: compiled structures kept.
      share_cache: share compiled steps with every switcher of this process with the same
        solver type, ``direct`` and ``readout`` (a structure then compiles once per
        process).

    Example (a cart heading for p = 3 at 2 m/s is given a 1 m/s speed limit):
      >>> import jax
      >>> from mpcbuilder import OCP, MPPI, Primitive, convert_fields, pytree_dataclass, static
      >>> @pytree_dataclass
      ... class Cart(Primitive):  # a unit mass on a line, u = (force,)
      ...     goal: jax.Array = 0.0
      ...     v_max: jax.Array = 10.0
      ...     name: str = static("cart")
      ...     input_names = ("force",)
      ...     def __post_init__(self): convert_fields(self, ("goal", "v_max"))
      ...     def state_spec(self): return {"p": (), "v": ()}
      ...     def dynamics(self, x, u): return {"p": x["v"], "v": u[0]}
      ...     def cost(self, s): return (s.x["p"] - self.goal) ** 2
      ...     def inequality_names(self): return ("v_max",)
      ...     def inequality(self, s): return jax.numpy.abs(s.x["v"])[None] - self.v_max
      >>> def task(goal, v_max):  # both OCPs are rebuilt like this every step
      ...     return OCP(Cart(goal=goal, v_max=v_max), u_min=(-2.0,), u_max=(2.0,), dt=0.1)
      >>> switcher = Switcher(MPPI(num_samples=256, noise_std=(1.0,)), n_max=30, rho=(30, 30))
      >>> state = switcher.init(task(3.0, 5.0))
      >>> x0 = {"p": 0.0, "v": 2.0}
      >>> result, state = switcher.step(task(3.0, 5.0), task(3.0, 1.0), state, x0)
      >>> result.mode.name, result.switching, state.n_iocp, result.violation.constraint
      ('IOCP', True, 1, 'v_max')
      >>> while result.mode is Mode.IOCP:  # the iOCP slows the cart down under the limit
      ...     x0 = {"p": x0["p"] + 0.1 * x0["v"], "v": x0["v"] + 0.1 * float(result.u[0])}
      ...     result, state = switcher.step(task(3.0, 5.0), task(3.0, 1.0), state, x0)
      >>> result.accepted, result.iocp_steps > 1, state.n_iocp, abs(x0["v"]) <= 1.0
      (True, True, 0, True)
    """

    def __init__(
        self,
        solver: Any,
        n_max: int = 50,
        rho: tuple[float, float] = (3.0, 3.0),
        readout: Readout | None = None,
        direct: bool = False,
        cache_size: int = 32,
        share_cache: bool = False,
        rho_growth: float | None = None,
        include_target_cost: bool = False,
        iocp_margin: float | None = None,
        iocp_guard: float | None = None,
        lesser_evil: bool = False,
        self_iocp: bool = True,
    ):
        if readout is not None and getattr(solver.params, "predict", True) is False:
            raise ValueError("a readout needs the solver's predicted trajectory: predict=True")
        if int(n_max) < 0:
            raise ValueError(f"n_max must be >= 0, got {n_max}")
        self.solver = solver
        self.n_max = int(n_max)
        self.rho = np.asarray(rho, np.float32)
        if self.rho.shape != (2,) or not np.isfinite(self.rho).all() or (self.rho < 0).any():
            raise ValueError(f"rho must be two finite numbers >= 0, got {rho!r}")
        if rho_growth is not None and not (math.isfinite(rho_growth) and rho_growth > 0):
            raise ValueError(f"rho_growth must be a finite number > 0, got {rho_growth!r}")
        self.rho_growth = None if rho_growth is None else float(rho_growth)
        if iocp_margin is not None and not (math.isfinite(iocp_margin) and iocp_margin >= 0):
            raise ValueError(f"iocp_margin must be a finite number >= 0, got {iocp_margin!r}")
        self.iocp_margin = None if iocp_margin is None else float(iocp_margin)
        if iocp_guard is not None and not (math.isfinite(iocp_guard) and iocp_guard >= 0):
            raise ValueError(f"iocp_guard must be a finite number >= 0, got {iocp_guard!r}")
        self.iocp_guard = None if iocp_guard is None else float(iocp_guard)
        self.include_target_cost = bool(include_target_cost)
        self.lesser_evil = bool(lesser_evil)
        self.self_iocp = bool(self_iocp)
        self.readout = readout
        self.direct = bool(direct)
        pure = type(solver).pure_step
        self._step = _step_cache(
            pure,
            self.direct,
            readout,
            cache_size,
            share_cache,
            self.include_target_cost,
            self.lesser_evil,
        )
        # what the compiled step gets: the pair alone (the paper's iOCP), or with the options
        self._rho: Any = self.rho
        if any(v is not None for v in (self.rho_growth, self.iocp_margin, self.iocp_guard)):
            self._rho = {"rho": self.rho}
            if self.rho_growth is not None:
                self._rho["growth"] = np.float32(self.rho_growth)
            if self.iocp_margin is not None:
                self._rho["margin"] = np.float32(self.iocp_margin)
            if self.iocp_guard is not None:
                self._rho["guard"] = np.float32(self.iocp_guard)

    @property
    def weights(self) -> Any:
        """The iOCP's weights as the compiled step takes them: the ``(rho_g, rho_h)`` pair,
        or a mapping with ``"rho"`` and the options set (``"growth"``, ``"margin"``,
        ``"guard"``), for callers that run :func:`switched_step` themselves."""
        return self._rho

    @property
    def compilations(self) -> int:
        """Compilations so far in this switcher's (possibly shared) step cache."""
        return self._step.compilations

    def init(self, ocp: OCP, key: Any = 0) -> SwitcherState:
        """A fresh state: the solver's initial state for ``ocp``, no iOCP steps."""
        return SwitcherState(self.solver.init(ocp, key), 0)

    @staticmethod
    def retarget(state: SwitcherState) -> SwitcherState:
        """The state for a new target (another task than the one pending): the count of
        consecutive iOCP steps belongs to one switch, so it starts again at 0."""
        return state._replace(n_iocp=0)

    def step(
        self,
        prev: OCP,
        target: OCP | None,
        state: SwitcherState,
        x0: Mapping[str, Any],
        assist_prev: bool | None = None,
    ) -> tuple[SwitchResult, SwitcherState]:
        """One control step of Algorithm 2.

        Args:
          prev: ``O_prev``, the OCP being executed, built from the current numbers.
          target: ``O_task``, the commanded OCP, from the current numbers; None (or
            ``prev`` itself) when no switch is pending: ``prev`` is then checked and
            solved as the target (and, if it turned infeasible, assisted by
            ``iOCP(prev, prev)``, as Algorithm 2 does, unless ``self_iocp=False``).
          state: from :meth:`init` or the previous step.
          x0: the measured state.
          assist_prev: with no switch pending, whether an infeasible ``prev`` is assisted
            by ``iOCP(prev, prev)`` on this step; None: ``self_iocp``. False solves it as
            itself, e.g. for the tasks of yours that the iOCP should not hold back (a
            traced limit of 0: no recompilation). Ignored while a switch is pending.

        Raises:
          ValueError: ``assist_prev=True`` on a switcher built with ``self_iocp=False``.

        Returns:
          ``(result, state)``; see :class:`SwitchResult` for what the caller does next.
        """
        switching = target is not None and target is not prev
        if assist_prev and not self.self_iocp:
            raise ValueError("assist_prev=True needs a switcher built with self_iocp=True")
        assist = self.self_iocp if assist_prev is None else bool(assist_prev)
        target = prev if target is None else target
        x0 = {k: as_float(v) for k, v in x0.items()}
        params = self.solver.params
        if self.direct:
            out = self._step(params, target, state.solver, x0)
        else:
            n = np.int32(state.n_iocp)
            n_max = np.int32(self.n_max if switching or assist else 0)
            pending = np.asarray(switching)
            out = self._step(params, prev, target, self._rho, state.solver, n, n_max, x0, pending)
        u = np.asarray(out.u)  # the one host transfer that must wait for the solve
        mode = Mode(int(out.mode))
        feasible = bool(out.feasibility.feasible)
        n_next = state.n_iocp + 1 if mode is Mode.IOCP else 0  # as switch() computed it
        result = SwitchResult(
            u=u,
            mode=mode,
            switching=switching,
            accepted=switching and mode is Mode.TARGET,
            rejected=switching and mode is Mode.PREV,
            iocp_steps=n_next if mode is Mode.IOCP else state.n_iocp,
            feasible=feasible,
            lesser_evil=self.lesser_evil
            and not self.direct
            and mode is Mode.TARGET
            and not feasible,
            violation=None if feasible else out.feasibility.violation(target),
            feasibility=out.feasibility,
            path=out.path,
            cost=out.cost,
            ess=out.ess,
        )
        return result, SwitcherState(out.solver_state, n_next)
