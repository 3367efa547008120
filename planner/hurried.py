"""An offline stand-in for the LVLM task planner: the "hurried driver".

This is an EMULATION of the decisions GPT-4o made in the paper (Section V: "The passengers
say, 'I'm in a hurry.'"), not a model of an LLM and not a good driving rule. It exists so that
the closed loop, the demo and the tests run with no network. What it copies from the paper
is the statistics that matter to MPC Builder: a planner that weaves through congested traffic
by lane changes, mostly checks the gap in the target lane, and sometimes does not.

Rules, in order, at each call of :meth:`HurriedDriverPlanner.plan`:

1. Feedback: after ASSISTED for a lane change, ask for the same one again (MPC Builder is
   working on it); after REJECTED, do not ask for that target lane again for
   ``retry_cooldown`` seconds, as an LLM reading "rejected" in its prompt would not.
2. Mid-manoeuvre (the ego more than 1 m from its closest lane centre, or a lane change it
   asked for and that was not rejected is not finished yet, up to ``finish_timeout``):
   IDLE, "finish the lane change".
3. Not blocked (no leader within ``look_ahead`` m bumper gap, or the leader is at least
   ``desired_speed - slow_margin`` fast): IDLE (or FASTER with ``speed_commands``).
4. Blocked: a neighbouring lane on the road "looks faster" if its expected speed (leader speed
   plus what its extra room buys over ``horizon`` s, capped at ``desired_speed``) beats the
   current lane's by ``min_advantage`` m/s, or, once blocked for ``patience`` s, by
   ``impatient_advantage`` (the hurried driver settles for any lane about as good); the best
   such lane is the target (ties at random).
5. Gap check in the target lane: both bumper gaps >= ``min_gap`` (5 m = d_safe^acc - car
   length, :func:`unsafe_at_decision`). If the gap is too small, with probability
   ``recklessness`` it asks for the lane change anyway ("looks like it fits"); otherwise it
   tries the other lane, else waits (IDLE, or SLOWER with ``speed_commands`` when close).

``safety_instruction`` selects the default recklessness for the paper's two prompt conditions.

Calibration of :data:`DEFAULT_RECKLESSNESS`, first in a stand-in loop.
Measured with :func:`benchmarks.calibration.measure_unsafe_fraction` (run it with
``python -m benchmarks.calibration``): the adapter's default scenario (3 lanes, 40
vehicles of which 10 behind, density 2, 50 s, continuous 20 Hz); the ego driven by
:class:`~benchmarks.calibration.SimpleDriver` (IDM, v0 = 30 m/s, T = 1 s, plus
highway-env's own lane-change steering law); the planner called every 20 control steps
(1 Hz) plus any assist steps; a lane change unsafe at its decision held for up to 50 steps
while the speed is nudged to open the gap, then executed (feedback FEASIBLE) or dropped
(REJECTED), a crude stand-in for Algorithm 2. Unsafe fraction = lane-change decisions unsafe
at decision (:func:`unsafe_at_decision`) / all lane-change decisions, seeds 0-15 pooled:

============  ============  ======  ================  ================================
recklessness  LC decisions  unsafe  measured fraction  expected from the 84 gap draws
============  ============  ======  ================  ================================
0.05          71            7       9.9 %             6.2 % (0.06: 7.3 %)
1.0           81            22      27.2 %            27.2 %
============  ============  ======  ================  ================================

Earlier 8-seed sweeps (seeds 0-7): p = 0 / 0.1 / 0.2 / 0.35 / 0.5 / 0.75 / 1 gave 0 / 10 /
17.5 / 24 / 26 / 32 / 32 % of about 40-47 decisions each (before the speed nudge). With about
70 decisions the raw fraction has a standard error of about 3 points at 7 %, so the defaults
use the expectation ``p * draws / (safe + p * draws)``: every too-small gap the planner meets
is a draw that turns unsafe with probability p.

Re-calibrated in the MPC loop (LVLM-MPCBuilder, experiment seeds from 100, 1000 steps,
``python benchmarks/paper_table.py --no-safety-instruction``; a first run, 30 episodes with
the instruction and 14 without): at recklessness 0.06, 2 of 89 lane-change decisions
(2.2 %) were unsafe at decision; at 1.0 without the instruction, 20 of 53 (38 %), so
about p = 0.38 of the moments this planner wants a lane change have a too-small gap here.
The unsafe fraction is ``r p / (1 - p + r p)``, which is 7 % at r = 0.12.

- With the safety instruction: 0.12 (the paper's GPT-4o: 9/133 = 6.8 %).
- Without: 1.0, i.e. a too-small gap never stops it (the paper: (52 + 10) / 158 = 39 %).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from mpcbuilder.driving.commands import Command
from mpcbuilder.driving.envs.gaps import (
    SAFE_LANE_CHANGE_GAP,
    LaneGaps,
    lane_gaps,
    unsafe_at_decision,
)
from mpcbuilder.driving.feedback import Feedback, SwitchStatus
from mpcbuilder.driving.menu import MenuEntry, Verdict
from mpcbuilder.driving.scene import Observation
from planner.base import Decision

__all__ = [
    "DEFAULT_RECKLESSNESS",
    "HurriedDriverPlanner",
    "unsafe_at_decision",
]

#: Default probability of ignoring a too-small gap, by ``safety_instruction`` (see the
#: calibration in the module docstring: about 7 % unsafe with, the 27 % ceiling without).
DEFAULT_RECKLESSNESS: dict[bool, float] = {True: 0.12, False: 1.0}


@dataclasses.dataclass
class _Memory:
    """What the emulated LLM remembers within an episode."""

    last: Decision | None = None
    last_command: Command | None = None  # the last lane change asked for
    last_target: int | None = None  # and its target lane
    rejection_read: bool = False  # a repeated "rejected" report is one lesson, not many
    pending_target: int | None = None  # accepted lane change not finished yet
    pending_since: float = 0.0
    blocked_since: float | None = None
    cooldown: dict[int, float] = dataclasses.field(default_factory=dict)  # lane -> until [s]


class HurriedDriverPlanner:
    """Emulated "I'm in a hurry" LLM planner (see the module docstring for the rules).

    Args:
      safety_instruction: the prompt has the safety instruction (paper's main condition);
        selects the default ``recklessness``.
      recklessness: probability of asking for a lane change although the gap is too small;
        None takes :data:`DEFAULT_RECKLESSNESS` for ``safety_instruction``.
      desired_speed: the speed the hurried driver wants [m/s].
      slow_margin: a leader slower than ``desired_speed - slow_margin`` is "slow" [m/s].
      look_ahead: a leader within this bumper gap can block [m].
      horizon: how far ahead the lane comparison looks [s].
      min_advantage: how much faster a lane must look to be worth a change [m/s].
      patience: after this long blocked [s] the driver gets impatient and settles for a lane
        that looks only ``impatient_advantage`` m/s faster (negative: about as slow).
      impatient_advantage: the impatient driver's threshold [m/s].
      min_gap: bumper gap to leader and follower in the target lane deemed safe [m].
      retry_cooldown: after a rejection, that target lane is not asked for again for this
        long [s].
      finish_timeout: give up waiting for an accepted lane change to finish after this [s].
      speed_commands: also use FASTER / SLOWER (the LVLM2PID command set).
      seed: seed used until :meth:`reset` gives another.

    Example:
      >>> obs = Observation(0.0, ego=(0, 4, 0, 25), vehicles=[(15, 4, 20, 0)],
      ...                   lane_centers=(0, 4, 8))
      >>> planner = HurriedDriverPlanner(recklessness=0.0)
      >>> planner.reset(seed=0)
      >>> planner.plan(obs, None).command in (Command.LANE_LEFT, Command.LANE_RIGHT)
      True
    """

    def __init__(
        self,
        safety_instruction: bool = True,
        recklessness: float | None = None,
        *,
        desired_speed: float = 30.0,
        slow_margin: float = 1.0,
        look_ahead: float = 40.0,
        horizon: float = 5.0,
        min_advantage: float = 1.0,
        patience: float = 4.0,
        impatient_advantage: float = -1.0,
        min_gap: float = SAFE_LANE_CHANGE_GAP,
        retry_cooldown: float = 5.0,
        finish_timeout: float = 5.0,
        speed_commands: bool = False,
        seed: int = 0,
    ) -> None:
        if recklessness is None:
            recklessness = DEFAULT_RECKLESSNESS[bool(safety_instruction)]
        if not 0.0 <= recklessness <= 1.0:
            raise ValueError(f"recklessness must be in [0, 1], got {recklessness}")
        self.safety_instruction = bool(safety_instruction)
        self.recklessness = float(recklessness)
        self.desired_speed = desired_speed
        self.slow_margin = slow_margin
        self.look_ahead = look_ahead
        self.horizon = horizon
        self.min_advantage = min_advantage
        self.patience = patience
        self.impatient_advantage = impatient_advantage
        self.min_gap = min_gap
        self.retry_cooldown = retry_cooldown
        self.finish_timeout = finish_timeout
        self.speed_commands = speed_commands
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """Forget the episode and reseed (None keeps the constructor's seed)."""
        if seed is not None:
            self._seed = int(seed)
        self._rng = np.random.default_rng(self._seed)
        self._mem = _Memory()
        self._menu: dict[Command, MenuEntry] = {}

    # -- the decision ----------------------------------------------------------------------

    def plan(
        self,
        observation: Observation,
        feedback: Feedback | None,
        menu: Sequence[MenuEntry] | None = None,
    ) -> Decision:
        """Decide the next command from the scene and MPC Builder's feedback.

        With MPC Builder's feasibility menu (opt-in), rule 5's gap check is the menu's
        verdict instead of the planner's own look at the gaps: a lane change it would
        take is "open" when MPC Builder found it feasible; recklessness still applies.
        """
        self._menu = {e.command: e for e in menu} if menu else {}
        decision = self._decide(observation, feedback)
        mem = self._mem
        mem.last = decision
        if decision.command.is_lane_change:
            mem.last_command, mem.last_target = decision.command, decision.info["target_lane"]
            if not decision.info.get("repeat"):
                mem.pending_target, mem.pending_since = mem.last_target, observation.time
                mem.blocked_since = None  # a new lane, a new patience
                mem.rejection_read = False
        return decision

    def _decide(self, obs: Observation, feedback: Feedback | None) -> Decision:
        mem = self._mem
        self._gap_draws = 0
        lane = obs.ego_lane
        now = obs.time
        self._read_feedback(feedback, now)

        # 1. Assisted: MPC Builder is making room, keep asking.
        if (
            feedback is not None
            and feedback.status is SwitchStatus.ASSISTED
            and feedback.command is mem.last_command
        ):
            return self._decision(
                feedback.command,
                f"MPC Builder is adjusting to make the move to lane {mem.last_target} possible; "
                "keep it.",
                lane,
                target=mem.last_target,
                repeat=True,
            )

        # 2. Finish what was started.
        off_centre = abs(obs.ego[1] - obs.lane_centers[lane])
        if mem.pending_target is not None:
            if (lane == mem.pending_target and off_centre < 1.0) or (
                now - mem.pending_since > self.finish_timeout
            ):
                mem.pending_target = None
        if off_centre > 1.0 or mem.pending_target is not None:
            return self._decision(Command.IDLE, "Finishing the lane change in progress.", lane)

        # 3. Blocked?
        here = lane_gaps(obs, lane)
        lead_speed = self.desired_speed if here.leader is None else float(here.leader[2])
        blocked = here.front_gap < self.look_ahead and lead_speed < (
            self.desired_speed - self.slow_margin
        )
        if not blocked:
            mem.blocked_since = None
            fast = self.speed_commands and obs.ego[3] < self.desired_speed - self.slow_margin
            return self._decision(
                Command.FASTER if fast else Command.IDLE,
                "The lane ahead is free; keep going" + (" and speed up." if fast else "."),
                lane,
            )

        # 4. A faster neighbour lane? Impatience lowers the bar.
        if mem.blocked_since is None:
            mem.blocked_since = now
        impatient = now - mem.blocked_since >= self.patience
        need = self.impatient_advantage if impatient else self.min_advantage
        v_here = self._expected_speed(here)
        options = []
        for command in (Command.LANE_LEFT, Command.LANE_RIGHT):
            target = lane + command.lane_offset
            if not 0 <= target < obs.n_lanes or mem.cooldown.get(target, -math.inf) > now:
                continue
            gaps = lane_gaps(obs, target)
            v = self._expected_speed(gaps)
            if v >= v_here + need:
                options.append((v, self._rng.random(), command, target, gaps))
        if not options:
            return self._wait(
                f"Stuck behind a {lead_speed:.0f} m/s car; no lane looks faster.", here, lane
            )
        options.sort(key=lambda o: (-o[0], o[1]))

        # 5. Gap check, sometimes skipped.
        for v, _, command, target, gaps in options:
            entry = self._menu.get(command)
            if entry is not None:
                is_open = entry.verdict is Verdict.FEASIBLE
                why = "MPC Builder says it is feasible"
            else:
                is_open, why = gaps.is_safe(self.min_gap), "the gap is open"
            if is_open:
                return self._decision(
                    command,
                    f"Leader at {lead_speed:.0f} m/s; lane {target} looks faster "
                    f"({v:.0f} m/s) and {why} ({gaps.min_gap:.0f} m): change.",
                    lane,
                    target=target,
                    gaps=gaps,
                )
            self._gap_draws += 1
            if self._rng.random() < self.recklessness:
                return self._decision(
                    command,
                    f"In a hurry: lane {target} looks faster ({v:.0f} m/s) and the gap "
                    "looks big enough: change.",
                    lane,
                    target=target,
                    gaps=gaps,
                    ignored_gap=True,
                )
        return self._wait(
            f"Lane {options[0][3]} looks faster but the gap is too small "
            f"({options[0][4].min_gap:.0f} m); wait.",
            here,
            lane,
        )

    # -- helpers ---------------------------------------------------------------------------

    def _read_feedback(self, feedback: Feedback | None, now: float) -> None:
        mem = self._mem
        # Feedback is about the last lane change asked for; anything else carries no lesson.
        if feedback is None or feedback.command is not mem.last_command:
            return
        if feedback.status is SwitchStatus.REJECTED and not mem.rejection_read:
            mem.cooldown[mem.last_target] = now + self.retry_cooldown
            mem.pending_target = None
            mem.rejection_read = True

    def _expected_speed(self, gaps: LaneGaps) -> float:
        """Leader speed plus the room beyond 2 * min_gap spent over ``horizon``, capped."""
        if gaps.leader is None or gaps.front_gap >= self.look_ahead:
            return self.desired_speed
        room = max(0.0, gaps.front_gap - 2 * self.min_gap)
        return min(self.desired_speed, float(gaps.leader[2]) + room / self.horizon)

    def _wait(self, why: str, here: LaneGaps, lane: int) -> Decision:
        close = here.ttc_front < 4.0 or here.front_gap < self.min_gap
        if self.speed_commands and close:
            return self._decision(Command.SLOWER, why + " Slow down.", lane)
        return self._decision(Command.IDLE, why, lane)

    def _decision(
        self,
        command: Command,
        rationale: str,
        lane: int,
        *,
        target: int | None = None,
        gaps: LaneGaps | None = None,
        ignored_gap: bool = False,
        repeat: bool = False,
    ) -> Decision:
        info = {
            "emulated": True,
            "lane": lane,
            "target_lane": lane if target is None else target,
            "ignored_gap": ignored_gap,
            "repeat": repeat,
            "recklessness": self.recklessness,
            # Too-small gaps met in this decision, each a chance to be reckless: lets a
            # calibration predict the unsafe fraction for another recklessness without
            # Bernoulli noise (see benchmarks.calibration).
            "gap_draws": self._gap_draws,
        }
        if gaps is not None:
            info["front_gap"], info["rear_gap"] = gaps.front_gap, gaps.rear_gap
        return Decision(command=command, rationale=rationale, info=info)
