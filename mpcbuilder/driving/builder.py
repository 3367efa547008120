"""MPC Builder: the one object a user drives (paper Fig. 2, Section IV).

``builder.step(observation, command)`` assigns primitives for the previous and the
commanded task from the *current* observation (the Primitive Assigner), composes both
OCPs with ⊕ (the MPC Composer), checks the commanded one and switches (the MPC Switcher,
Algorithm 2), solves, and returns the control with a report. Structures (LK/LC × CS/ACC,
and their iOCP pairs) are compiled once per process and kept in a bounded cache.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Literal

import jax.numpy as jnp
import numpy as np

from mpcbuilder.driving.abort_test import AbortTest
from mpcbuilder.driving.assigner import Assigner, HighwayAssigner
from mpcbuilder.driving.commands import MPC_COMMANDS, Command
from mpcbuilder.driving.composer import Composer
from mpcbuilder.driving.feedback import Feedback, SwitchStatus
from mpcbuilder.driving.menu import MenuEntry, menu_for
from mpcbuilder.driving.scene import Observation
from mpcbuilder.driving.step_report import LANE_REACHED, BuilderStats, StepReport
from mpcbuilder.driving.tasks import Task, TaskRefused, resolve
from mpcbuilder.feasibility import check_feasibility
from mpcbuilder.report import Violation
from mpcbuilder.solvers.mppi import MPPI
from mpcbuilder.switcher import Mode, Switcher, SwitcherState, SwitchResult


def _ego_xy(states: dict[str, Any]) -> Any:
    """The switcher's readout: predicted ego ``(x, y)`` per stage, ``(N + 1, 2)``."""
    return jnp.stack([states["x"], states["y"]], axis=-1)


class MPCBuilder:
    """Assigner + Composer + Switcher + solver, stepping once per control period.

    The switching itself (the check, Algorithm 2's decision and count, the fused solve) is
    :attr:`switcher`, a :class:`mpcbuilder.switcher.Switcher`; the builder adds the tasks
    around it: requests, lane-change completion and aborts, statistics, feedback.

    Args:
      solver: the sampling solver (default ``MPPI()``, K = 1024).
      assigner: primitive assignment rules (default :class:`HighwayAssigner`).
      composer: OCP composition (horizon, Δτ, U, ego model).
      n_max: iOCP step limit before rejection (paper: 50). 0 disables the iOCP: an
        infeasible switch is rejected at once (the paper's "without iOCP" ablation).
      rho: ``(rho_g, rho_h)`` of the iOCP penalty.
      rho_growth: None (the paper's constant ρ) or the factor by which ρ grows per
        consecutive iOCP step (:class:`~mpcbuilder.switcher.Switcher`).
      include_target_cost: the iOCP also minimises the target's cost ``J_B``.
      iocp_margin: None or the margin the iOCP aims inside the target's constraints by
        (:class:`~mpcbuilder.switcher.Switcher`).
      iocp_guard: None or the weight of ``O_prev``'s own violations in the iOCP's cost.
      lesser_evil: an infeasible lane change is taken when keeping the lane is infeasible
        too and no less so (:class:`~mpcbuilder.switcher.Switcher`), and, consistently, a
        lane change that turns infeasible is aborted only when keeping the origin lane is
        feasible or less infeasible than going on.
      self_iocp: True (Algorithm 2): the task being executed, if it turns infeasible with
        no switch pending, is assisted by ``iOCP(O, O)`` for up to ``n_max`` steps; False:
        it is solved as it is (:class:`~mpcbuilder.switcher.Switcher`); ``"keep_lane"``:
        only a kept lane is assisted so, a lane change being executed is solved as it is.
        Such a step's status is ASSISTED while the iOCP runs and INFEASIBLE when ``O``
        itself is solved though infeasible; the planner's feedback is not changed by it.
      abort_solves_keep: with ``lesser_evil``, that abort test checks "keep the origin
        lane" with a plan of its own (one more solve on the steps where a lane change
        being executed is infeasible), not with the lane change's inputs
        (:class:`~mpcbuilder.driving.abort_test.AbortTest`, ``docs/design/closed_loop.md``).
      abort_only_for_target_lane: with ``lesser_evil``, a lane change that fails its
        check only on what keeping the origin lane shares (a leader braking ahead, which
        leaving the lane escapes) is not aborted (:class:`~.abort_test.AbortTest`).
        Default False.
      idle_continues: IDLE while a lane change is in progress continues it, as repeating
        its command does: its gap constraints and its abort test stay until the ego
        reaches the target lane. False (the default): IDLE becomes "keep the target lane",
        which drops them for the rest of the manoeuvre.
      use_switcher: False solves the commanded OCP directly, with no check and no iOCP
        (the LVLM2MPC baseline).
      cache_size: compiled structures kept (for a shared cache: set by its first user).
      share_cache: share compiled steps with every other builder of this process that uses
        the same solver type and mode, so a structure compiles at most once per process
        (solver numbers such as λ are traced and shared; a different K is a different
        structure). False gives this builder a private cache, e.g. to count its
        compilations in isolation.
    """

    def __init__(
        self,
        solver: MPPI | None = None,
        assigner: Assigner | None = None,
        composer: Composer | None = None,
        n_max: int = 50,
        rho: tuple[float, float] = (3.0, 3.0),
        use_switcher: bool = True,
        cache_size: int = 32,
        share_cache: bool = True,
        rho_growth: float | None = None,
        include_target_cost: bool = False,
        iocp_margin: float | None = None,
        iocp_guard: float | None = None,
        lesser_evil: bool = False,
        self_iocp: bool | Literal["keep_lane"] = True,
        abort_solves_keep: bool = False,
        abort_only_for_target_lane: bool = False,
        idle_continues: bool = False,
    ):
        for name, on in (
            ("abort_solves_keep", abort_solves_keep),
            ("abort_only_for_target_lane", abort_only_for_target_lane),
        ):
            if on and not (lesser_evil and use_switcher):
                raise ValueError(
                    f"{name} changes the lesser-evil abort test: it needs "
                    "lesser_evil=True and use_switcher=True"
                )
        if self_iocp not in (True, False, "keep_lane"):
            raise ValueError(f"self_iocp must be True, False or 'keep_lane', got {self_iocp!r}")
        self.self_iocp = self_iocp
        self.abort_solves_keep = bool(abort_solves_keep)
        self.abort_only_for_target_lane = bool(abort_only_for_target_lane)
        self.idle_continues = bool(idle_continues)
        self.solver = solver if solver is not None else MPPI()
        if getattr(getattr(self.solver, "params", None), "predict", True) is False:
            raise ValueError(
                "MPCBuilder reports the solver's predicted path and cost every step: "
                "give it a solver with predict=True"
            )
        self.assigner = assigner if assigner is not None else HighwayAssigner()
        self.composer = composer if composer is not None else Composer()
        self.use_switcher = use_switcher
        self.switcher = Switcher(
            self.solver,
            n_max=n_max,
            rho=rho,
            readout=_ego_xy,
            direct=not use_switcher,
            cache_size=cache_size,
            share_cache=share_cache,
            rho_growth=rho_growth,
            include_target_cost=include_target_cost,
            iocp_margin=iocp_margin,
            iocp_guard=iocp_guard,
            lesser_evil=lesser_evil,
            self_iocp=bool(self_iocp),
        )
        self._state: SwitcherState | None = None  # solver state and iOCP count
        self.stats = BuilderStats()
        self._task: Task | None = None
        self._target: Task | None = None
        self._last_command: Command | None = None
        self._feedback: Feedback | None = None

    # ----- episode ---------------------------------------------------------------------
    def reset(self, obs: Observation, key: int = 0) -> None:
        """Start an episode: keep the ego's current lane, zero warm start."""
        self._task = self._target = Task.keep(obs.ego_lane)
        self._last_command = Command.IDLE
        self._feedback = None
        self.stats = BuilderStats()
        ocp = self.composer(self.assigner.assign(self._task, obs))
        self._state = self.switcher.init(ocp, key)

    @property
    def task(self) -> Task:
        """The task being executed (``O_prev``)."""
        self._require_reset()
        return self._task

    @property
    def target(self) -> Task:
        """The commanded task (equal to :attr:`task` unless a switch is pending)."""
        self._require_reset()
        return self._target

    @property
    def n_max(self) -> int:
        """The iOCP step limit (the switcher's)."""
        return self.switcher.n_max

    @property
    def rho(self) -> np.ndarray:
        """``(rho_g, rho_h)`` of the iOCP penalty (the switcher's)."""
        return self.switcher.rho

    @property
    def compilations(self) -> int:
        """Compilations so far in this builder's (possibly shared) step cache."""
        return self.switcher.compilations

    @property
    def solver_state(self) -> Any:
        """The solver's state after the last step (its nominal is what eq. 15 checks)."""
        self._require_reset()
        return self._state.solver

    def feedback(self) -> Feedback | None:
        """Feedback about the last command request, for the planner."""
        return self._feedback

    def warmup(self, obs: Observation) -> int:
        """Compile ahead of time every structure the highway tasks can produce.

        For the road of ``obs``: lane keep and lane change, each with constant speed and
        with ACC, and every (previous, target) pair of them the switcher can meet. Takes
        a few seconds per structure; afterwards no control step compiles. Does not change
        the builder's state.

        Returns:
          The number of compilations it triggered.
        """
        before = self.compilations
        lane = obs.n_lanes // 2
        y = float(obs.lane_centers[lane])
        ego = np.array([0.0, y, 0.0, 25.0])
        keep = Task.keep(lane)
        change = resolve(Command.LANE_LEFT if lane > 0 else Command.LANE_RIGHT, lane, obs.n_lanes)
        scenes = (  # a leader close ahead (ACC) and an empty road (CS)
            dataclasses.replace(
                obs, ego=ego, vehicles=np.array([[15.0, y, 20.0, 0.0]]), accelerations=np.zeros(1)
            ),
            dataclasses.replace(obs, ego=ego, vehicles=np.zeros((0, 4)), accelerations=np.zeros(0)),
        )
        pairs = [(keep, keep), (keep, change), (change, change), (change, keep)]
        if not self.use_switcher:
            pairs = [(t, t) for t in (keep, change)]
        for scene in scenes:
            ocps = {t: self.composer(self.assigner.assign(t, scene)) for t in (keep, change)}
            state = self.switcher.init(ocps[keep], 0)
            x0 = scene.ego_state()
            for prev, target in pairs:
                self.switcher.step(ocps[prev], ocps[target], state, x0)
            if self.abort_only_for_target_lane:  # the abort test's target-lane check
                alone = self._abort_test.target_lane_ocp(change, scene)
                check_feasibility(alone, x0, state.solver.nominal, state.solver.u_prev)
        return self.compilations - before

    # ----- the feasibility menu (beyond the paper, opt-in) -------------------------------
    def feasibility_menu(
        self, obs: Observation, commands: tuple[Command, ...] = MPC_COMMANDS
    ) -> tuple[MenuEntry, ...]:
        """What each command would meet if the planner gave it now (no state changes).

        Every command is resolved as :meth:`request` would (a repeat of the lane change
        in progress continues it; a lane off the road is refused), its target OCP is
        built from ``obs`` and checked as the switcher checks a target (eq. 15, with the
        shifted previous solution), all in one compiled call.

        Returns:
          One :class:`mpcbuilder.driving.menu.MenuEntry` per command, in order.
        """
        self._require_reset()
        return menu_for(self, obs, commands)

    # ----- commands --------------------------------------------------------------------
    def lane_change_in_progress(self, obs: Observation) -> bool:
        """Whether the task being executed is a lane change whose target lane the ego has
        not reached yet (``|y - y_target| >= LANE_REACHED`` in ``obs``)."""
        self._require_reset()
        current = self._task
        return current.is_lane_change and not self._reached(current, obs)

    def continues(self, command: Command, obs: Observation) -> bool:
        """Whether ``command`` continues the lane change in progress: it repeats it (not
        one more lane change: "keep changing lanes"), or it is IDLE with
        ``idle_continues``."""
        repeat = command is self.task.command
        idle = self.idle_continues and command is Command.IDLE
        return (repeat or idle) and self.lane_change_in_progress(obs)

    def request(self, command: Command, obs: Observation) -> None:
        """A new command from the planner (resolved against the committed lane)."""
        self._require_reset()
        current = self._task
        if command is Command.IDLE and self.lane_change_in_progress(obs):
            # continued with idle_continues, else it becomes "keep the target lane" below
            self.stats.idle_in_lane_change += 1
        if self.continues(command, obs):
            self._last_command = command
            self._retarget(current)  # "keep changing lanes": continue, not one more lane
            return
        self._last_command = command
        try:
            task = resolve(command, current.lane, obs.n_lanes)
        except TaskRefused as err:
            if command.is_lane_change:
                self.stats.lane_change_requests += 1
                self.stats.refused += 1
            self._retarget(current)
            violation = Violation(str(err), "lane", 0, 0.0, "refused")
            self._feedback = Feedback(command, SwitchStatus.REJECTED, 0, violation)
            return
        if task == self._target and task != current:
            return  # the pending switch asked for again: same request, iOCP count kept
        if task.is_lane_change:
            self.stats.lane_change_requests += 1
        self._retarget(task)
        self._feedback = None

    def _retarget(self, task: Task) -> None:
        if task != self._target:
            self._state = self.switcher.retarget(self._state)
        self._target = task

    # ----- control ---------------------------------------------------------------------
    def step(
        self, obs: Observation, command: Command | None = None
    ) -> tuple[np.ndarray, StepReport]:
        """One control step. ``command`` is a request when it differs from the last one.

        Returns:
          ``(u, report)`` with ``u = (a, delta)`` as a NumPy array.
        """
        t0 = time.perf_counter()
        self._require_reset()
        if command is not None and command != self._last_command:
            self.request(command, obs)
        x0 = obs.ego_state()
        target_ocp = self.composer(self.assigner.assign(self._target, obs))
        # Most steps have no switch pending: then O_prev is O_target (same task, same
        # observation), and assigning and composing it twice would only cost time.
        switching = self._target != self._task
        if switching:
            prev_ocp = self.composer(self.assigner.assign(self._task, obs))
        else:
            prev_ocp = target_ocp
        before = self._state
        # "keep_lane": a lane change being executed is not held back by iOCP(O, O)
        assist = False if self.self_iocp == "keep_lane" and self._task.is_lane_change else None
        res, self._state = self.switcher.step(
            prev_ocp, target_ocp if switching else None, self._state, x0, assist
        )
        u, violation = res.u, res.violation
        status = self._advance(res)
        abort_check = None
        if not res.feasible and not switching and self._executing_lane_change(obs):
            # with lesser_evil, the abort test (AbortTest); without, the abort is unconditional
            if self.switcher.lesser_evil:
                abort_check = self._abort_test.check(self._task, res, obs, x0, before.solver)
            if abort_check is not None and not abort_check.aborted:
                self.stats.abort_declined += 1
            else:
                self._abort(violation)
        if self._task.is_lane_change and self._reached(self._task, obs):
            self.stats.completed += 1
            self._task = self._target = Task.keep(self._task.lane)
        report = StepReport(
            status=status,
            task=self._task,
            target=self._target,
            switching=self._target != self._task,
            iocp_steps=self._state.n_iocp,
            violation=violation,
            path=np.asarray(res.path),
            cost=float(res.cost),
            latency_s=time.perf_counter() - t0,
            ess=float(res.ess),
            abort_check=abort_check,
        )
        return u, report

    def _advance(self, res: SwitchResult) -> SwitchStatus:
        """Apply the switcher's outcome to the task bookkeeping and the statistics (the
        iOCP count is the switcher's: ``res.iocp_steps``, ``self._state.n_iocp``)."""
        command = self._target.command
        switching, steps, violation = res.switching, res.iocp_steps, res.violation
        if res.mode is Mode.TARGET:  # always, in direct mode
            if switching and self._target.is_lane_change:
                if res.lesser_evil:
                    self.stats.lesser_evil += 1
                elif steps:
                    self.stats.assisted += 1
                else:
                    self.stats.accepted_directly += 1
            # Feedback is about the planner's last command: a switch the builder made on its
            # own (back to the origin lane after an abort) must not overwrite it.
            if (switching and command is self._last_command) or self._feedback is None:
                self._feedback = Feedback(command, SwitchStatus.FEASIBLE, steps)
            self._task = self._target
            return SwitchStatus.FEASIBLE
        if res.mode is Mode.IOCP:
            if switching:
                self._feedback = Feedback(command, SwitchStatus.ASSISTED, steps, violation)
            return SwitchStatus.ASSISTED
        if not switching:  # Mode.PREV: the task being executed, solved as it is though infeasible
            return SwitchStatus.INFEASIBLE
        # Mode.PREV: rejected; revert so later steps do not retry until a new command.
        if self._target.is_lane_change:
            self.stats.rejected += 1
        self._feedback = Feedback(command, SwitchStatus.REJECTED, steps, violation)
        self._target = self._task
        return SwitchStatus.REJECTED

    def _executing_lane_change(self, obs: Observation) -> bool:
        """A lane change is being executed and the ego has not left its origin lane yet."""
        task = self._task
        return (
            self.use_switcher
            and task.is_lane_change
            and self._target == task
            and obs.ego_lane == task.origin
        )

    @property
    def _abort_test(self) -> AbortTest:
        # derived on use, so that it always tests with the builder's current parts
        return AbortTest(
            self.assigner,
            self.composer,
            self.solver,
            solves_keep=self.abort_solves_keep,
            only_for_target_lane=self.abort_only_for_target_lane,
        )

    def _abort(self, violation: Violation | None) -> None:
        """The lane change being executed turned infeasible (a car closing in the target
        lane) before the ego left its lane: switch back to keeping the origin lane.

        Beyond the paper, whose switcher only guards the moment of switching: without
        this, the iOCP of the lane change with itself holds the car on the lane line while
        the target lane's traffic passes alongside. The switch back is committed at once,
        not checked by the switcher: Algorithm 2 falls back on the previous OCP, and here
        that is the lane change that has just turned infeasible. Run as the iOCP's
        ``O_prev``, its cost kept steering into the closing gap: with a LANE_LEFT from
        lane 2 (seed 101, K = 256) the car crossed into the target lane behind a slower
        leader, 22 degrees off the road's heading, and crashed 1.8 s later. The planner
        is told the command was rejected, and may ask again.
        """
        task = self._task
        self.stats.aborted += 1
        self._feedback = Feedback(task.command, SwitchStatus.REJECTED, 0, violation)
        self._task = self._target = Task.keep(task.origin)
        self._state = self.switcher.retarget(self._state)

    @staticmethod
    def _reached(task: Task, obs: Observation) -> bool:
        return abs(obs.ego[1] - obs.lane_centers[task.lane]) < LANE_REACHED

    def _require_reset(self) -> None:
        if self._task is None:
            raise RuntimeError("call MPCBuilder.reset(observation) before stepping")
