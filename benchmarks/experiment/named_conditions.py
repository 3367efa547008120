"""The named conditions of the experiment: the paper's settings, its ablations, and the
options beyond the paper, each a :class:`~benchmarks.experiment.condition.Condition`.

:data:`CONDITIONS` maps their names (the command line's, the JSONL's) to them;
:func:`literal_part_condition` and :func:`sweep_condition` make the parametrised ones.
Re-exported by :mod:`benchmarks.experiment.conditions`. Nothing heavy is imported here.
"""

from __future__ import annotations

from typing import Any

from benchmarks.experiment.condition import Condition

#: The paper's main setting (Table II).
MAIN = Condition("main", "safety instruction in the prompt, iOCP on (Table II)")
#: Table III: the prompt without the safety instruction.
NO_SAFETY = Condition(
    "no_safety", "no safety instruction in the prompt (Table III)", safety_instruction=False
)
#: Fig. 7: LVLM-MPCBuilder with the iOCP off (n_max = 0: an infeasible switch is rejected
#: at once). Only the proposed method has an iOCP to switch off.
NO_IOCP = Condition(
    "no_iocp", "LVLM-MPCBuilder without iOCP assistance (Fig. 7)", methods=("mpcbuilder",), n_max=0
)
#: Table I's literal forms (not in the paper's tables; the notes' measured departure).
LITERAL = Condition(
    "literal",
    "Table I's literal costs: one indicator per primitive, Euclidean distance",
    methods=("mpcbuilder", "direct"),
    literal=True,
)

#: Beyond the paper: the planner decides with MPC Builder's feasibility menu in view.
MENU = Condition(
    "menu",
    "MPC Builder's feasibility menu before each decision (beyond the paper)",
    methods=("mpcbuilder",),
    feasibility_menu=True,
)

#: Beyond the paper: the NPCs see the ego as what it is, a follower with a target speed
#: (the MPC methods' reference, 30 m/s), so MOBIL may cut in ahead of it as it does ahead
#: of LVLM2PID's ego (issue #14; see HighwayConfig.ego_target_speed).
EGO_SEEN = Condition(
    "ego_seen",
    "the NPCs see the ego as a follower with a target speed (beyond the paper)",
    ego_target_speed=30.0,
)
#: The paper's Algorithm 2 as written: without the lesser-evil rule (see MPCBuilder's
#: ``lesser_evil``), which the other conditions use.
ALGORITHM2 = Condition(
    "algorithm2",
    "LVLM-MPCBuilder with Algorithm 2 as written (no lesser-evil rule)",
    methods=("mpcbuilder",),
    lesser_evil=False,
)

#: Beyond Algorithm 2: no iOCP of a task with itself. A task being executed that turned
#: infeasible with no switch pending is solved as it is, as LVLM2MPC solves it; the iOCP
#: only assists switches. Probed at commit 85e4756 (docs/design/iocp.md): on the 30 seeds
#: the closest approach was LVLM2MPC's, where iOCP(O_LC, O_LC) in spawn scenes came closer.
NO_SELF_IOCP = Condition(
    "no_self_iocp",
    "LVLM-MPCBuilder's iOCP only assists switches, not the task being executed (beyond the paper)",
    methods=("mpcbuilder",),
    self_iocp=False,
)

#: Beyond Algorithm 2: the iOCP of a task with itself for a kept lane only. A lane change
#: being executed that turned infeasible is solved as it is (as in ``no_self_iocp``); a
#: kept lane that turned infeasible (a leader braking) is assisted by iOCP(O_LK, O_LK).
#: Probed with a scratch patch at commit 4073588 (docs/design/iocp.md).
SELF_IOCP_KEEP_LANE = Condition(
    "self_iocp_keep_lane",
    "LVLM-MPCBuilder's iOCP of a task with itself holds a kept lane only, not a lane change "
    "(beyond the paper)",
    methods=("mpcbuilder",),
    self_iocp="keep_lane",
)

#: The tuned ACC, named: since the builder's default became this ACC (a leader that may
#: brake as hard as the ego is assumed to, 4 m/s^2, and an ACC that takes over as soon as
#: that distance reaches the leader), it is ``main``, and its episodes share main's keys.
#: Kept so that the commands of the measurements that chose it still run (the rear-end
#: collisions found at scale were behind leaders braking from ~18 to ~5 m/s,
#: docs/at_scale.md); Table I's ACC is ``literal_braking_leader`` (``--literal-parts``).
BRAKING_LEADER = Condition(
    "braking_leader",
    "the ACC allows for a leader braking at 4 m/s^2 and engages at its safety distance "
    "(the default since it was measured; beyond the paper)",
    methods=("mpcbuilder", "direct"),
    leader_decel=4.0,
    engage_at_safe_distance=True,
)
#: Beyond the paper: braking_leader, and the ACC predicts its leader at the leader's
#: measured braking (held until it stops) instead of at constant speed: the collisions of
#: braking_abort at scale were behind leaders braking at 5-6 m/s^2 (docs/design/closed_loop.md).
MEASURED_BRAKING = Condition(
    "measured_braking",
    "braking_leader, and the ACC predicts its leader at the leader's measured braking "
    "(beyond the paper)",
    methods=("mpcbuilder", "direct"),
    leader_decel=4.0,
    engage_at_safe_distance=True,
    predict_leader_braking=True,
)
#: Beyond the paper: MPPI raises its temperature until 1 % of the samples carry weight,
#: so that the warm start cannot take all the weight for many steps in a row.
ESS_FLOOR = Condition(
    "ess_floor",
    "MPPI keeps an effective sample size of at least 1 % of K (beyond the paper)",
    methods=("mpcbuilder", "direct"),
    min_ess=0.01,
)

#: Beyond the paper: three MPPI updates per control step (each from the last, fresh noise).
#: In the spawn scenes of the near-miss work (seeds 115, 118, 121: spawned close behind a
#: braking leader, a zero warm start) one update a step brakes hard only by step 2-4 and
#: leaves the steering to one sample's noise (docs/design/iocp.md).
MPPI_ITERATIONS = Condition(
    "mppi_iterations",
    "both MPC methods run three MPPI updates per control step (beyond the paper)",
    methods=("mpcbuilder", "direct"),
    mppi_iterations=3,
)

#: Beyond the paper: three MPPI updates per step with ESS_FLOOR's floor. Where no sample is
#: feasible each update's weights sit on one sample and add its noise to the input, so
#: three updates can add three such draws a step (seed 320, docs/at_scale.md).
MPPI_ITERATIONS_ESS = Condition(
    "mppi_iterations_ess",
    "both MPC methods run three MPPI updates per control step with the ESS floor at 1 % "
    "of K (beyond the paper)",
    methods=("mpcbuilder", "direct"),
    mppi_iterations=3,
    min_ess=0.01,
)

#: Beyond the paper: braking_leader, and MPPI's ESS floor at 5 % of K: in the episodes that
#: braking_leader's relatives lose, the ego is held in the iOCP with no feasible sample and
#: MPPI's weights on one sample (ESS 1), whose noise is the input applied
#: (docs/design/closed_loop.md).
BRAKING_ESS = Condition(
    "braking_ess",
    "braking_leader, and MPPI keeps an effective sample size of at least 5 % of K "
    "(beyond the paper)",
    methods=("mpcbuilder", "direct"),
    leader_decel=4.0,
    engage_at_safe_distance=True,
    min_ess=0.05,
)

#: Beyond the paper: the abort test of a lane change that turned infeasible checks keeping
#: the origin lane with a plan solved for it, not with the lane change's own inputs (which
#: fail it as much: the declined aborts found at scale, docs/design/closed_loop.md).
ABORT_SOLVED = Condition(
    "abort_solved",
    "LVLM-MPCBuilder's abort test solves for keeping the origin lane (beyond the paper)",
    methods=("mpcbuilder",),
    abort_solves_keep=True,
)
#: Both fixes of the collisions found at scale together.
BRAKING_ABORT = Condition(
    "braking_abort",
    "braking_leader and abort_solved together (beyond the paper)",
    methods=("mpcbuilder",),
    leader_decel=4.0,
    engage_at_safe_distance=True,
    abort_solves_keep=True,
)

#: Beyond the paper: measured_braking and abort_solved, and a lane change that fails its
#: check only on what keeping the lane shares (the ego lane's leader) goes on instead of
#: being aborted: braking_abort's collisions at scale followed aborts behind braking leaders.
TARGET_LANE_ABORT = Condition(
    "target_lane_abort",
    "measured_braking and abort_solved, LVLM-MPCBuilder aborting a lane change only for "
    "the target lane (beyond the paper)",
    methods=("mpcbuilder",),
    leader_decel=4.0,
    engage_at_safe_distance=True,
    predict_leader_braking=True,
    abort_solves_keep=True,
    abort_only_for_target_lane=True,
)

#: ``highway_builder(**PREVIOUS_OPTIONS)`` (also a Condition's fields) is the builder before
#: commit 6541000: the keep-out ellipse blind to heading, Algorithm 1's iOCP penalty on g_B,
#: IDLE as "keep the target lane". PREVIOUS_DEFAULT shares the keys of the rows measured
#: as ``main`` then (docs/design/iocp.md).
PREVIOUS_OPTIONS: dict[str, Any] = dict(iocp_margin=0.0, turned_bodies=False, idle_continues=False)
PREVIOUS_DEFAULT = Condition(
    "previous_default",
    "both MPC methods as the default was before turned bodies, the iOCP margin and IDLE "
    "continuing a lane change",
    methods=("mpcbuilder", "direct"),
    **PREVIOUS_OPTIONS,
)

#: The iOCP margin alone, as measured before it was part of the default: at 300 seeds
#: 123 / 72 against 102 / 87, but on seed 3 an evasion passing 0.04 m from a car in the
#: next lane, which the ellipse blind to heading allowed (docs/design/iocp.md).
IOCP_MARGIN = Condition(
    "iocp_margin",
    "LVLM-MPCBuilder's iOCP aims 1 m inside the target's feasible set, alone (beyond the paper)",
    methods=("mpcbuilder",),
    iocp_margin=1.0,
    turned_bodies=False,
    idle_continues=False,
)

#: Turned bodies alone, as measured before they were part of the default.
TURNED_BODIES = Condition(
    "turned_bodies",
    "both MPC methods' keep-out region accounts for the bodies' headings, alone (beyond the paper)",
    methods=("mpcbuilder", "direct"),
    iocp_margin=0.0,
    turned_bodies=True,
    idle_continues=False,
)

#: Turned bodies and the margin with IDLE as "keep the target lane": the default less
#: IDLE continuing. On seed 111 of the 30 it made an unsafe lane change after an IDLE
#: mid-manoeuvre, which IDLE continuing removes (docs/design/iocp.md).
TURNED_MARGIN = Condition(
    "turned_margin",
    "turned bodies and the iOCP margin, IDLE keeping the target lane (beyond the paper)",
    methods=("mpcbuilder",),
    iocp_margin=1.0,
    turned_bodies=True,
    idle_continues=False,
)

#: IDLE continuing a lane change alone (its gap constraints and abort test stay, where
#: "keep the target lane" drops them), as measured before it was part of the default.
IDLE_CONTINUES = Condition(
    "idle_continues",
    "LVLM-MPCBuilder continues a lane change in progress on IDLE, alone (beyond the paper)",
    methods=("mpcbuilder",),
    iocp_margin=0.0,
    turned_bodies=False,
    idle_continues=True,
)

#: All three, named: the default since they were chosen together at 300 seeds and on the
#: 30 (docs/at_scale.md, docs/design/iocp.md), so its episodes share main's keys; kept so
#: that the commands of the measurements that chose it still run.
TURNED_MARGIN_IDLE = Condition(
    "turned_margin_idle",
    "turned bodies, the iOCP margin and IDLE continuing a lane change (the default)",
    methods=("mpcbuilder",),
    iocp_margin=1.0,
    turned_bodies=True,
    idle_continues=True,
)

#: Beyond the paper: a keep-lane task's ACC follows its own lane's leader while the ego is
#: across the line (back from an evasion), not only the leader of the lane nearest the ego.
#: Measured worse on seeds 100-399 (a new collision, twice the unsafe lane changes:
#: docs/at_scale.md); kept as the measured alternative.
TASK_LANE_LEADER = Condition(
    "task_lane_leader",
    "both MPC methods' ACC follows the kept lane's leader when nearer (beyond the paper)",
    methods=("mpcbuilder", "direct"),
    task_lane_leader=True,
)

CONDITIONS: dict[str, Condition] = {
    c.name: c
    for c in (
        MAIN,
        NO_SAFETY,
        NO_IOCP,
        LITERAL,
        MENU,
        EGO_SEEN,
        ALGORITHM2,
        NO_SELF_IOCP,
        SELF_IOCP_KEEP_LANE,
        BRAKING_LEADER,
        MEASURED_BRAKING,
        ESS_FLOOR,
        MPPI_ITERATIONS,
        MPPI_ITERATIONS_ESS,
        BRAKING_ESS,
        ABORT_SOLVED,
        BRAKING_ABORT,
        TARGET_LANE_ABORT,
        PREVIOUS_DEFAULT,
        IOCP_MARGIN,
        TURNED_BODIES,
        TURNED_MARGIN,
        IDLE_CONTINUES,
        TURNED_MARGIN_IDLE,
        TASK_LANE_LEADER,
    )
}


def literal_part_condition(part: str) -> Condition:
    """The tuned configuration with one Table I form reverted (``literal_<part>``)."""
    from mpcbuilder.driving.envs.highway_setup import literal_parts

    literal_parts((part,))  # raises ValueError for a name that is not one of the parts
    return Condition(
        f"literal_{part}",
        f"Table I's literal form for {part} only (LVLM-MPCBuilder)",
        methods=("mpcbuilder",),
        literal=(part,),
    )


def sweep_condition(recklessness: float) -> Condition:
    """The recklessness-sweep point ``recklessness`` (offline planner, all methods)."""
    return Condition(
        f"reckless_{recklessness:g}",
        f"offline planner with recklessness {recklessness:g}",
        recklessness=float(recklessness),
    )
