"""The report's own sections beyond the paper's: all metrics, every episode, failures, compute.

Each a list of Markdown lines, from the groups of :func:`~benchmarks.experiment.aggregate.
group_rows` and their aggregates; the definitions section says what every count means.
"""

from __future__ import annotations

from collections.abc import Sequence

from benchmarks.experiment.aggregate import NEAR_MISS, SWITCH_COUNTS, inf_if_none
from benchmarks.experiment.conditions import METHOD_NAMES, METHODS, Condition
from benchmarks.experiment.markdown import frac, mean_ci, num, pct, pct_ci, row

__all__ = [
    "all_metrics",
    "compute",
    "definitions",
    "episodes",
    "failed_episodes",
    "metric_choices",
    "near_misses",
]


def all_metrics(
    aggs: dict, conditions: Sequence[Condition], failed: dict[tuple[str, str], int]
) -> list[str]:
    """The safety and the efficiency tables; ``failed``: failed episodes per group."""
    out = [
        "## All metrics, per condition and method",
        "",
        "Safety. Rates with Wilson 95 % CIs; counts are totals over the finished episodes "
        "(*failed*: episodes whose every attempt died or timed out, in none of the counts).",
        "",
        row(
            "condition",
            "method",
            "episodes",
            "failed",
            "success",
            "success 95 % CI",
            "collisions",
            "off-road",
            "LC decisions",
            "unsafe at decision [%]",
            "reckless (planner)",
            "LCs executed",
            "safe LC [%]",
            "safe LC 95 % CI",
            "assisted",
            "rejected",
            "refused (no lane)",
        ),
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for c in conditions:
        for m in METHODS:
            if (c.name, m) not in aggs and failed.get((c.name, m)):
                out.append(row(f"`{c.name}`", METHOD_NAMES[m], 0, failed[(c.name, m)], *["–"] * 13))
    keys = [(c.name, m) for c in conditions for m in METHODS if (c.name, m) in aggs]
    for cond, m in keys:
        a = aggs[(cond, m)]
        mpcb = m == "mpcbuilder"
        out.append(
            row(
                f"`{cond}`",
                METHOD_NAMES[m],
                a["episodes"],
                failed.get((cond, m), 0),
                frac(a["success_k"], a["episodes"]),
                pct_ci(a["success"]),
                a["collisions"],
                a["offroad"],
                a["lane_change_decisions"],
                pct(a["unsafe_at_decision"]),
                a["reckless_decisions"],
                a["lane_changes_executed"],
                pct(a["safe_lc"]),
                pct_ci(a["safe_lc"]),
                a["assisted"] if mpcb else "–",
                a["rejected"] if mpcb else "–",
                a["refused"] if m != "pid" else "–",
            )
        )
    out += [
        "",
        "Efficiency, comfort and timing. Means with bootstrap 95 % CIs over episodes. "
        "Min TTC: the smallest time-to-collision to the leader in the ego's lane over all "
        "episodes, and the median of the per-episode minima (∞: never closing in). "
        "Controller latency: the median of the per-episode p50 and the largest per-episode "
        "p99, compile steps excluded (LVLM2PID: the whole highway-env step, its controller "
        "runs inside it).",
        "",
        row(
            "condition",
            "method",
            "planning steps",
            "travel distance [m]",
            "mean speed [m/s]",
            "RMS jerk [m/s³]",
            "min TTC [s]",
            "median min TTC [s]",
            "planner failures",
            "latency p50 [ms]",
            "latency p99 [ms]",
        ),
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for cond, m in keys:
        a = aggs[(cond, m)]
        out.append(
            row(
                f"`{cond}`",
                METHOD_NAMES[m],
                a["planning_steps"],
                mean_ci(a["travel_distance"], 0),
                mean_ci(a["mean_speed"], 2),
                mean_ci(a["rms_jerk"], 1),
                num(a["min_ttc"]),
                num(a["median_min_ttc"]),
                a["planner_fallbacks"],
                num(a["latency_p50"]),
                num(a["latency_p99"]),
            )
        )
    return out + [""]


def per_method(aggs: dict, conditions: Sequence[Condition], cells) -> list[str]:
    """One table row per (condition, method) that has an aggregate: its name, then
    ``cells(aggregate)``; and a blank line after the table."""
    out = [
        row(f"`{c.name}`", METHOD_NAMES[m], *cells(aggs[(c.name, m)]))
        for c in conditions
        for m in METHODS
        if (c.name, m) in aggs
    ]
    return out + [""]


def metric_choices(aggs: dict, conditions: Sequence[Condition]) -> list[str]:
    """Where a definition of the metric matters: lane changes cut short by a crash, IDLE
    asked during a lane change, and cars whose lane the metric and the assigner disagree on.
    """

    def cell(x):
        return "–" if x is None else x

    out = [
        "## Where the definitions matter",
        "",
        "*Unfinished LCs*: lane changes that ended in a collision or off the road before the "
        "ego settled in the target lane (counted as executed and unsafe). *IDLE in an LC*: "
        "IDLE answered while a lane change was under way, which MPC Builder continues "
        "(``idle_continues``, the highway default) or turns into keeping the target lane "
        "(LaneChange's gap constraints and the abort path dropped for the rest of the "
        "manoeuvre); *then unsafe*: the target-lane bumper gap fell below 5 m, or the "
        "episode crashed, before the ego settled there or its task left that lane; *min "
        "gap*: the smallest such gap. *Membership differs*: control steps and lane-change "
        "decisions "
        "where the metric's lane membership (body overlap) and the assigner's (nearest "
        "lane centre) give the target lane different leaders or followers; *verdict "
        "differs*: decisions whose safe/unsafe verdict differs between the two. – : rows "
        "from a run before these counts existed.",
        "",
        row(
            "condition",
            "method",
            "unfinished LCs",
            "IDLE in an LC",
            "then unsafe",
            "min gap [m]",
            "membership differs: steps",
            "decisions",
            "verdict differs",
        ),
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    return out + per_method(
        aggs,
        conditions,
        lambda a: (
            cell(a["lane_changes_unfinished"]),
            cell(a["idle_in_lane_change"]),
            cell(a["idle_in_lane_change_unsafe"]),
            num(inf_if_none(a["idle_in_lane_change_min_gap_m"])),
            cell(a["membership_differs_steps"]),
            cell(a["membership_differs_decisions"]),
            cell(a["membership_verdict_differs_decisions"]),
        ),
    )


def near_misses(aggs: dict, conditions: Sequence[Condition]) -> list[str]:
    """The closest approach to the leader in the ego's own lane, per method: over whole
    episodes and over MPC Builder's iOCP steps only, each with the seed it happened in;
    then the clearance between bodies, any car (a second table)."""

    def cell(x):
        return "–" if x is None else f"{x[0]:.2f} (seed {x[1]})"

    out = [
        "## Near misses",
        "",
        "Smallest bumper gap to the leader in the ego's own lane and smallest time-to-"
        "collision to it (while closing), over all episodes, with the seed; then the same "
        "over the control steps in which MPC Builder solved the iOCP. *Lesser evil*: lane "
        "changes MPC Builder took although infeasible, keeping the lane being no less so; "
        "*aborts*: lane changes it called back before the ego left its lane, and "
        "*declined*: steps where it did not, going back being no better. – : never (no "
        "iOCP step, never closing in), or rows from a run before these figures existed.",
        "",
        row(
            "condition",
            "method",
            "min gap [m]",
            "min TTC [s]",
            "min gap, iOCP steps [m]",
            "min TTC, iOCP steps [s]",
            "lesser evil",
            "aborts",
            "declined",
        ),
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    out += per_method(
        aggs,
        conditions,
        lambda a: (
            tuple(cell(a.get(k)) for k in NEAR_MISS[:4])
            + tuple("–" if a[k] is None else str(a[k]) for k in SWITCH_COUNTS)
        ),
    )
    out += [
        "",
        "Between the ego's body and **any car's**, blind to lanes (`min_clearance_m`: "
        "heading-rotated 5 m x 2 m bodies in their bounding boxes, negative once the boxes "
        "overlap; TTC of a car in the ego's path, ahead or behind): an evasion across a "
        "line meets the cars it swerves towards, which the own-lane figures do not see.",
        "",
        row("condition", "method", "min clearance [m]", "min TTC [s]", "min clearance, iOCP [m]"),
        "|---|---|---:|---:|---:|",
    ]
    return out + per_method(
        aggs, conditions, lambda a: tuple(cell(a.get(k)) for k in NEAR_MISS[4:])
    )


def episodes(groups: dict, conditions: Sequence[Condition]) -> list[str]:
    out = [
        "## Episodes",
        "",
        row(
            "condition",
            "method",
            "seed",
            "success",
            "distance [m]",
            "LC decisions",
            "LCs executed",
            "safe LCs",
            "assisted",
            "rejected",
            "min TTC [s]",
            "min LC gap [m]",
        ),
        "|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for c in conditions:
        if c.name.startswith("reckless_"):
            continue  # the sweep's episodes are summarised above; the JSONL has them all
        for m in METHODS:
            g = groups.get((c.name, m))
            if not g:
                continue
            for r in g["rows"]:
                gaps = [inf_if_none(e["min_gap"]) for e in r["lane_change_events"]]
                fate = (
                    "yes"
                    if r["success"]
                    else ("collision" if r["collision"] else ("off-road" if r["offroad"] else "no"))
                )
                out.append(
                    row(
                        f"`{c.name}`",
                        METHOD_NAMES[m],
                        r["seed"],
                        fate,
                        f"{r['travel_distance_m']:.0f}",
                        r["lane_change_decisions"],
                        r["lane_changes_executed"],
                        r["safe_lane_changes"],
                        r["assisted"] if m == "mpcbuilder" else "–",
                        r["rejected"] if m == "mpcbuilder" else "–",
                        num(inf_if_none(r["min_ttc_s"])),
                        num(min(gaps), 1) if gaps else "–",
                    )
                )
            for f in g.get("failed", ()):
                out.append(row(f"`{c.name}`", METHOD_NAMES[m], f["seed"], "**failed**", *["–"] * 8))
    return out + [""]


def failed_episodes(groups: dict, conditions: Sequence[Condition]) -> list[str]:
    """Every failed episode with its reason and attempts (nothing when none failed)."""
    lines = []
    for c in conditions:
        for m in METHODS:
            for f in groups.get((c.name, m), {}).get("failed", ()):
                attempts = "; ".join(f.get("attempt_reasons") or [f["reason"]])
                lines.append(row(f"`{c.name}`", METHOD_NAMES[m], f["seed"], f["reason"], attempts))
    if not lines:
        return []
    return [
        "## Failed episodes",
        "",
        f"{len(lines)} episode{'s' * (len(lines) != 1)} failed every attempt (a worker "
        "that died, an episode past the timeout, an exception); each is a failure record in "
        "the JSONL and in none of the counts above. A resume keeps them failed; "
        "`--retry-failed` runs them again.",
        "",
        row("condition", "method", "seed", "reason", "attempts"),
        "|---|---|---:|---|---|",
        *lines,
        "",
    ]


def definitions(steps_label: str) -> list[str]:
    return [
        "## Definitions",
        "",
        f"- **Episode**: {steps_label} at 20 Hz in highway-env's `highway-v0` (3 lanes, 40 "
        "other vehicles of which 10 start behind the ego, density 2); one seed fixes the scene, "
        "the planner's draws and MPPI's key. LVLM2PID plans at 1 Hz and is recorded at 20 Hz "
        "(the meta-action at the planning step, IDLE in between), so every method's "
        "trajectory is measured on the same 20 Hz samples.",
        "- **Success**: no collision and never off the road for the whole episode.",
        "- **Planning step**: one call of the planner. **Lane-change decision**: a planning "
        "step answering LANE_LEFT or LANE_RIGHT that starts a lane change: a fallback is no "
        "decision, and neither is a repeat of the lane change under way, which the "
        "controller continues (MPC Builder's `continues`; for LVLM2PID, a repeat that "
        "highway-env clips at the road's edge). A decision is scored against the lane the "
        "controller resolves it against (the committed lane; for LVLM2PID highway-env's "
        "target lane).",
        "- **Lane change executed**: the ego, settled (|y − y_lane| ≤ 0.5 m) in one lane, "
        "becomes settled in another. Its window runs from the last settled step in the old "
        "lane to the first settled step in the new one. A lane change under way when the "
        "episode ends in a collision or off the road counts too, as unsafe.",
        "- **Safe lane change**: over that whole window, the bumper gaps (longitudinal, "
        "centre distance − 5 m) to the leader and the follower in the target lane stay "
        "≥ d_safe^acc − 5 m = 5 m; the minimum over the window is compared. A car belongs to "
        "a lane when its body overlaps it. The same ground-truth test for every method "
        "(`mpcbuilder.driving.envs.metrics`). **Safe-LC rate** = safe / executed lane changes, "
        "pooled over episodes.",
        "- **Unsafe at decision**: a lane-change decision whose target-lane gap (same 5 m "
        "test, at the planning step) is too small, or whose target lane is off the road.",
        "- **Assisted / rejected**: lane-change switches that MPC Builder's feasibility "
        "check found infeasible and that the iOCP then made feasible / that it gave up on "
        "after n_max steps (n_max = 0: at once). Re-instantiating the same task is no switch.",
        "- **Min TTC**: gap to the leader in the ego's lane / closing speed, while closing.",
        "- **Min clearance**: the distance between the ego's body and the nearest car's, "
        "whatever its lane: each 5 m x 2 m body, turned by its heading, in its axis-aligned "
        "bounding box, and the distance between the boxes (negative when they overlap; "
        "positive proves no contact). Its TTC is that of a car in the ego's path (the boxes "
        "overlapping sideways), ahead or behind (`mpcbuilder.driving.envs.clearance`).",
        "- **RMS jerk**: of the applied acceleration's finite differences.",
        "- **Planner failures**: planning steps where the planner fell back to keeping the "
        "current task (timeout, unparsable answer); never for the offline planner.",
        "- **Failed episode**: one whose every attempt (two by default) ended without a "
        "result: its worker process died (out of memory, a crash, a kill), it ran past the "
        "per-episode timeout (`--episode-timeout`), or it raised. It is counted per "
        "condition and method (*failed*) and in none of the other counts or rates, which "
        "cover the finished episodes only.",
        "",
    ]


def compute(aggs: dict, conditions: Sequence[Condition]) -> list[str]:
    out = [
        "## Compute",
        "",
        "Summed over the episodes of each group (from the rows, so a resumed run reports "
        "the same); wall time per episode includes the steps that compiled a new MPC "
        "structure.",
        "",
        row(
            "condition",
            "method",
            "episodes",
            "control steps",
            "episode wall, total [s]",
            "per episode [s]",
            "compile steps",
        ),
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    total = 0.0
    for c in conditions:
        for m in METHODS:
            a = aggs.get((c.name, m))
            if a is None:
                continue
            total += a["wall_s"]
            out.append(
                row(
                    f"`{c.name}`",
                    METHOD_NAMES[m],
                    a["episodes"],
                    a["steps"],
                    f"{a['wall_s']:.0f}",
                    f"{a['wall_s'] / a['episodes']:.1f}",
                    a["compilations"],
                )
            )
    out += [
        "",
        f"Total episode compute: {total:.0f} s (episodes shared between conditions "
        "are counted in each).",
        "",
    ]
    return out
