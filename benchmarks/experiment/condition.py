"""What a condition of the experiment is: :class:`Condition`, and the methods it applies to.

The named conditions (``main`` and its ablations, the options beyond the paper) are
:mod:`benchmarks.experiment.named_conditions`; how they become episodes is
:mod:`benchmarks.experiment.conditions`, which re-exports both.
Nothing heavy is imported here (see that module).
"""

from __future__ import annotations

import dataclasses

METHODS: tuple[str, ...] = ("mpcbuilder", "direct", "pid")

#: The paper's names of the methods.
METHOD_NAMES: dict[str, str] = {
    "mpcbuilder": "LVLM-MPCBuilder",
    "direct": "LVLM2MPC",
    "pid": "LVLM2PID",
}


@dataclasses.dataclass(frozen=True)
class Condition:
    """One experimental condition (a column of the paper's tables, or an ablation).

    Attributes:
      name: identifier used on the command line, in the JSONL and in the report.
      title: a one-line description for the report.
      methods: the methods the condition is run for.
      safety_instruction: the prompt contains the safety instruction (for an LVLM planner;
        for the offline planner it selects the default recklessness).
      recklessness: the offline planner's probability of ignoring a too-small gap; None
        takes its default for ``safety_instruction``.
      n_max: iOCP step limit of LVLM-MPCBuilder (0: reject infeasible switches at once).
      literal: Table I's literal costs: True for all six forms, or a tuple of the parts
        of :data:`~mpcbuilder.driving.envs.highway_setup.LITERAL_PARTS` to revert alone.
      lesser_evil: LVLM-MPCBuilder takes an infeasible lane change when keeping the lane is
        infeasible too and no less so, and aborts alike (beyond Algorithm 2; on by
        default, off in the ``algorithm2`` condition).
      self_iocp: LVLM-MPCBuilder assists a task being executed that turned infeasible
        with ``iOCP(O, O)``, as Algorithm 2 does (True, the default); False solves it as
        it is (:class:`~mpcbuilder.Switcher`'s ``self_iocp``; the ``no_self_iocp``
        condition); ``"keep_lane"`` assists a kept lane so, not a lane change
        (:class:`~mpcbuilder.driving.MPCBuilder`; the ``self_iocp_keep_lane`` condition).
      ego_target_speed: the NPCs see the ego as a follower with this target speed
        (:class:`~mpcbuilder.driving.envs.highway_config.HighwayConfig`); None: as
        highway-env ships.
      feasibility_menu: MPC Builder checks every command before each decision and the
        planner sees the verdicts (beyond the paper; LVLM-MPCBuilder only).
      leader_decel: the ACC's safety distance allows for the leader braking this hard
        [m/s^2] (:class:`~mpcbuilder.primitives.AdaptiveCruise`; 0: a constant-speed
        leader, as Table I has it). None: the builder's default for ``literal``
        (:func:`~mpcbuilder.driving.envs.highway_setup.highway_assigner`: 4 m/s^2, 0 with
        the ``braking_leader`` part literal).
      engage_at_safe_distance: the ACC takes over once its safety distance reaches the
        leader (:class:`~mpcbuilder.driving.HighwayAssigner`; False: at ``2 d_ref``).
        None: the builder's default for ``literal``, like ``leader_decel``.
      predict_leader_braking: the ACC predicts its leader at the leader's measured braking
        (:class:`~mpcbuilder.driving.HighwayAssigner`; False: at constant speed).
      min_ess: MPPI's effective-sample-size floor, a fraction of K (0: none).
      mppi_iterations: MPPI updates per control step, both MPC methods (1: the paper's).
      abort_solves_keep: LVLM-MPCBuilder's abort test checks keeping the origin lane with
        a plan of its own (:class:`~mpcbuilder.driving.MPCBuilder`; False: with the lane
        change's inputs).
      abort_only_for_target_lane: LVLM-MPCBuilder does not abort a lane change that fails
        only on its longitudinal constraints (:class:`~mpcbuilder.driving.MPCBuilder`).
      iocp_margin: LVLM-MPCBuilder's iOCP penalises ``max(0, g_B + margin)``: it aims this
        far inside the target's feasible set [m] (:class:`~mpcbuilder.Switcher`; 0: the
        paper's penalty on ``g_B``). None: the builder's default for ``literal``
        (:func:`~mpcbuilder.driving.envs.highway_setup.highway_builder`: 1 m, 0 with the
        ``iocp_margin`` part literal).
      turned_bodies: both MPC methods' keep-out region around the surrounding vehicles
        accounts for the bodies' headings (``SurroundingVehicles(heading="theta")``;
        False: centre to centre, blind to heading). None: the builder's default for
        ``literal`` (True, False with the ``turned_bodies`` part literal).
      idle_continues: both MPC methods continue a lane change in progress when the planner
        says IDLE, with its gap constraints and abort test (:class:`~mpcbuilder.driving.
        MPCBuilder`; False: IDLE becomes "keep the target lane"). None: the builder's
        default (True, :func:`~mpcbuilder.driving.envs.highway_setup.highway_builder`).
      task_lane_leader: both MPC methods' ACC follows a kept lane's leader when it is
        nearer than the ego lane's (``HighwayAssigner.task_lane_leader``).
    """

    name: str
    title: str
    methods: tuple[str, ...] = METHODS
    safety_instruction: bool = True
    recklessness: float | None = None
    n_max: int = 100  # highway_setup.HIGHWAY_N_MAX (the paper: 50); a test checks they agree
    literal: bool | tuple[str, ...] = False
    feasibility_menu: bool = False
    lesser_evil: bool = True
    self_iocp: bool | str = True
    ego_target_speed: float | None = None
    leader_decel: float | None = None
    engage_at_safe_distance: bool | None = None
    predict_leader_braking: bool = False
    min_ess: float = 0.0
    mppi_iterations: int = 1
    abort_solves_keep: bool = False
    abort_only_for_target_lane: bool = False
    iocp_margin: float | None = None
    turned_bodies: bool | None = None
    task_lane_leader: bool = False
    idle_continues: bool | None = None
