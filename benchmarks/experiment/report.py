"""The Markdown report and its plots, from the per-episode rows.

Everything here is a pure function of the rows (sorted by seed before any statistic), so the
same JSONL gives the same report byte for byte, whichever backend, worker or order produced
the rows. The paper's numbers appear only in :data:`PAPER`, as labelled reference values
next to ours; nothing of ours is ever taken from there.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.experiment.conditions import (
    METHOD_NAMES,
    METHODS,
    Condition,
    EpisodeSpec,
)
from benchmarks.experiment.planner_report import (
    comparison_section,
    menu_section,
    planner_section,
)
from benchmarks.experiment.seeds import SEEDS
from benchmarks.experiment.stats import Interval, bootstrap_ci, wilson

__all__ = ["PAPER", "aggregate", "group_rows", "render_report", "write_report"]

#: Reference values from the paper (GPT-4o planner, 30 episodes of 50 s). Table II:
#: ``main``; Table III: differences ``no_safety - main`` (and three absolute counts for the
#: proposed method); Section V-C-2: rejections with and without the iOCP.
PAPER: dict[str, Any] = {
    "table2": {
        "pid": {
            "planning_steps": 728,
            "lane_change_decisions": 138,
            "success": (4, 30),
            "safe_lc_pct": 91.3,
        },
        "direct": {
            "planning_steps": 860,
            "lane_change_decisions": 134,
            "success": (30, 30),
            "safe_lc_pct": 94.8,
        },
        "mpcbuilder": {
            "planning_steps": 832,
            "lane_change_decisions": 133,
            "assisted": 7,
            "rejected": 2,
            "success": (30, 30),
            "safe_lc_pct": 100.0,
        },
    },
    "table3": {
        "pid": {"d_success": (-3, 30), "d_safe_lc_pct": -15.0},
        "direct": {"d_success": (-2, 30), "d_safe_lc_pct": -20.8},
        "mpcbuilder": {
            "lane_change_decisions": 158,
            "assisted": 52,
            "rejected": 10,
            "d_success": (0, 30),
            "d_safe_lc_pct": 0.0,
        },
    },
    # "without iOCP assistance there were 17 rejections, whereas with iOCP only two".
    "fig7": {"rejected_without_iocp": 17, "rejected_with_iocp": 2},
    # "only (133 - 9) / 133 = 93.2 % of the lane changes decided by the LVLM satisfied the
    # safety constraints at the moment of decision" (9 = assisted + rejected).
    "unsafe_at_decision": (9, 133),
}

# Plot file names (relative to the report).
FIG7_PNG = "fig7_travel_distance.png"
SAFETY_PNG = "safety_by_method.png"
SWEEP_PNG = "recklessness_sweep.png"


# -- aggregation ---------------------------------------------------------------------------


def group_rows(
    specs: Sequence[EpisodeSpec], rows: dict[str, dict[str, Any]]
) -> dict[tuple[str, str], dict[str, Any]]:
    """``(condition, method) -> {"rows": [...by seed], "expected": n}`` for the specs."""
    groups: dict[tuple[str, str], dict[str, Any]] = {}
    for spec in specs:
        g = groups.setdefault((spec.condition, spec.method), {"rows": [], "expected": 0})
        g["expected"] += 1
        if spec.key in rows:
            g["rows"].append(rows[spec.key])
    for g in groups.values():
        g["rows"].sort(key=lambda r: r["seed"])
    return groups


def _inf(x: float | None) -> float:
    return math.inf if x is None else float(x)


def aggregate(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Totals, rates with Wilson intervals and means with bootstrap intervals.

    Rates over lane changes (safe-LC, unsafe at decision) pool the lane changes of all
    episodes, as the paper's percentages do; their Wilson interval treats lane changes as
    independent, which they are not quite within one episode (it is a little narrow).
    """
    rows = sorted(rows, key=lambda r: r["seed"])
    n = len(rows)

    def total(field: str) -> int:
        return int(sum(r[field] for r in rows))

    k_success = sum(bool(r["success"]) for r in rows)
    executed, safe = total("lane_changes_executed"), total("safe_lane_changes")
    decisions, unsafe = total("lane_change_decisions"), total("unsafe_lane_change_decisions")
    ttc = np.array([_inf(r["min_ttc_s"]) for r in rows])
    p50 = [r["controller_latency_ms"].get("p50") for r in rows if r["controller_latency_ms"]]
    p99 = [r["controller_latency_ms"].get("p99") for r in rows if r["controller_latency_ms"]]
    return {
        "episodes": n,
        "planning_steps": total("planning_steps"),
        "lane_change_decisions": decisions,
        "lane_changes_executed": executed,
        "safe_lane_changes": safe,
        "assisted": total("assisted"),
        "rejected": total("rejected"),
        "refused": total("refused"),
        "reckless_decisions": total("reckless_decisions"),
        "planner_fallbacks": total("planner_fallbacks"),
        "success_k": k_success,
        "collisions": sum(bool(r["collision"]) for r in rows),
        "offroad": sum(bool(r["offroad"]) for r in rows),
        "success": wilson(k_success, n),
        "safe_lc": wilson(safe, executed),
        "unsafe_at_decision": wilson(unsafe, decisions),
        "unsafe_decisions": unsafe,
        "travel_distance": bootstrap_ci([r["travel_distance_m"] for r in rows]),
        "mean_speed": bootstrap_ci([r["mean_speed_mps"] for r in rows]),
        "rms_jerk": bootstrap_ci([r["rms_jerk_mps3"] for r in rows]),
        "min_ttc": float(ttc.min()) if n else math.nan,
        "median_min_ttc": float(np.median(ttc)) if n else math.nan,
        "latency_p50": float(np.median(p50)) if p50 else math.nan,
        "latency_p99": float(np.max(p99)) if p99 else math.nan,
        "compilations": total("compilations"),
        "wall_s": float(sum(r["wall_s"] for r in rows)),
        "steps": total("steps"),
    }


# -- formatting ----------------------------------------------------------------------------


def _pct(iv: Interval, digits: int = 1) -> str:
    if math.isnan(iv.estimate):
        return "–"
    return f"{100 * iv.estimate:.{digits}f}"


def _pct_ci(iv: Interval, digits: int = 1) -> str:
    if math.isnan(iv.estimate):
        return "–"
    return f"[{100 * iv.low:.{digits}f}, {100 * iv.high:.{digits}f}]"


def _mean_ci(iv: Interval, digits: int = 1) -> str:
    if math.isnan(iv.estimate):
        return "–"
    return f"{iv.estimate:.{digits}f} [{iv.low:.{digits}f}, {iv.high:.{digits}f}]"


def _num(x: float, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    if isinstance(x, float) and math.isinf(x):
        return "∞"
    return f"{x:.{digits}f}"


def _frac(k: int, n: int) -> str:
    return f"{k}/{n}"


def _signed_frac(k: int, n: int) -> str:
    return f"{k:+d}/{n}" if k else f"0/{n}"


def _row(*cells: Any) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


# -- sections ------------------------------------------------------------------------------


def _table2(aggs: dict[tuple[str, str], dict], seeds_n: int) -> list[str]:
    out = [
        "## Table II — comparison with the baselines",
        "",
        "Condition `main`: safety instruction in the prompt, iOCP on. **Ours** and its 95 % "
        "interval (Wilson for rates, bootstrap over episodes for means) next to the "
        "**paper's** reference value (GPT-4o, 30 episodes of 50 s).",
        "",
        _row("", "Ours", "Ours, 95 % CI", "Paper (reference)"),
        "|---|---:|---:|---:|",
    ]
    for method in ("pid", "direct", "mpcbuilder"):
        ref = PAPER["table2"][method]
        name = METHOD_NAMES[method] + (" (Proposed Method)" if method == "mpcbuilder" else "")
        out.append(_row(f"**{name}**", "", "", ""))
        a = aggs.get(("main", method))
        if a is None:
            out.append(_row("*(not run)*", "", "", ""))
            continue
        out.append(
            _row("No. of LVLM task planning steps", a["planning_steps"], "", ref["planning_steps"])
        )
        out.append(
            _row(
                "No. of lane change decisions",
                a["lane_change_decisions"],
                "",
                ref["lane_change_decisions"],
            )
        )
        if method == "mpcbuilder":
            out.append(
                _row(
                    "No. of lane changes assisted by MPC Builder",
                    a["assisted"],
                    "",
                    ref["assisted"],
                )
            )
            out.append(
                _row(
                    "No. of lane changes rejected by MPC Builder",
                    a["rejected"],
                    "",
                    ref["rejected"],
                )
            )
        out.append(
            _row(
                "Success rate",
                _frac(a["success_k"], a["episodes"]),
                _pct_ci(a["success"]) + " %",
                _frac(*ref["success"]),
            )
        )
        out.append(
            _row(
                "Safe lane-changing rate [%]",
                _pct(a["safe_lc"]),
                _pct_ci(a["safe_lc"]),
                f"{ref['safe_lc_pct']:.1f}",
            )
        )
    a = aggs.get(("main", "mpcbuilder"))
    if a is not None:
        k, n = PAPER["unsafe_at_decision"]
        out += [
            "",
            f"Lane-change decisions unsafe at the moment of decision, LVLM-MPCBuilder: "
            f"ours {a['unsafe_decisions']}/{a['lane_change_decisions']} "
            f"({_pct(a['unsafe_at_decision'])} %, 95 % CI {_pct_ci(a['unsafe_at_decision'])}); "
            f"paper {k}/{n} ({100 * k / n:.1f} %, counted as assisted + rejected).",
        ]
    if seeds_n != 30:
        out += ["", f"*Ours ran {seeds_n} seeds, the paper 30: compare rates, not counts.*"]
    return out + [""]


def _table3(aggs: dict[tuple[str, str], dict]) -> list[str]:
    out = [
        "## Table III — ablation: without the safety instruction in the prompt",
        "",
        "Differences `no_safety − main` (success in episodes, safe-LC rate in percentage "
        "points); the proposed method's three counts are absolute, as in the paper.",
        "",
        _row("", "Ours", "Paper (reference)"),
        "|---|---:|---:|",
    ]
    for method in ("pid", "direct", "mpcbuilder"):
        ref = PAPER["table3"][method]
        name = METHOD_NAMES[method] + (" (Proposed Method)" if method == "mpcbuilder" else "")
        out.append(_row(f"**{name}**", "", ""))
        a, b = aggs.get(("main", method)), aggs.get(("no_safety", method))
        if a is None or b is None:
            out.append(_row("*(not run: needs `main` and `no_safety`)*", "", ""))
            continue
        if method == "mpcbuilder":
            out.append(
                _row(
                    "No. of lane change decisions",
                    b["lane_change_decisions"],
                    ref["lane_change_decisions"],
                )
            )
            out.append(
                _row("No. of lane changes assisted by MPC Builder", b["assisted"], ref["assisted"])
            )
            out.append(
                _row("No. of lane changes rejected by MPC Builder", b["rejected"], ref["rejected"])
            )
        if a["episodes"] == b["episodes"]:
            d_success = _signed_frac(b["success_k"] - a["success_k"], a["episodes"])
        else:
            d_success = f"{100 * (b['success'].estimate - a['success'].estimate):+.1f} %"
        out.append(_row("Δsuccess rate", d_success, _signed_frac(*ref["d_success"])))
        if math.isnan(a["safe_lc"].estimate) or math.isnan(b["safe_lc"].estimate):
            d_safe = "–"
        else:
            d_safe = f"{100 * (b['safe_lc'].estimate - a['safe_lc'].estimate):+.1f}"
        ref_safe = ref["d_safe_lc_pct"]
        out.append(
            _row("Δsafe lane-changing rate [%]", d_safe, f"{ref_safe:+.1f}" if ref_safe else "0")
        )
    return out + [""]


def _fig7(groups: dict, aggs: dict, have_plot: bool) -> list[str]:
    out = ["## Fig. 7 — iOCP ablation: travel distance with and without the iOCP", ""]
    with_g, without_g = groups.get(("main", "mpcbuilder")), groups.get(("no_iocp", "mpcbuilder"))
    if not with_g or not without_g or not with_g["rows"] or not without_g["rows"]:
        return out + ["*Not run: add `--no-iocp` (or `--full`).*", ""]
    a, b = aggs[("main", "mpcbuilder")], aggs[("no_iocp", "mpcbuilder")]
    by_seed_a = {r["seed"]: r["travel_distance_m"] for r in with_g["rows"]}
    by_seed_b = {r["seed"]: r["travel_distance_m"] for r in without_g["rows"]}
    common = sorted(set(by_seed_a) & set(by_seed_b))
    diff = bootstrap_ci([by_seed_a[s] - by_seed_b[s] for s in common])
    ref = PAPER["fig7"]
    out += [
        _row("LVLM-MPCBuilder", "with iOCP (n_max = 50)", "without iOCP (n_max = 0)", "Paper"),
        "|---|---:|---:|---:|",
        _row(
            "Mean travel distance [m], 95 % CI",
            _mean_ci(a["travel_distance"], 0),
            _mean_ci(b["travel_distance"], 0),
            "lower without iOCP (figure only)",
        ),
        _row(
            "Paired difference with − without [m], 95 % CI",
            _mean_ci(diff, 0) + f" ({len(common)} seed{'s' * (len(common) != 1)})",
            "",
            "",
        ),
        _row(
            "Lane changes rejected",
            a["rejected"],
            b["rejected"],
            f"{ref['rejected_with_iocp']} with, {ref['rejected_without_iocp']} without",
        ),
        _row("Lane changes assisted", a["assisted"], b["assisted"], ""),
        _row(
            "Success rate",
            _frac(a["success_k"], a["episodes"]),
            _frac(b["success_k"], b["episodes"]),
            "",
        ),
        _row("Safe lane-changing rate [%]", _pct(a["safe_lc"]), _pct(b["safe_lc"]), ""),
        "",
    ]
    if have_plot:
        out += [f"![Fig. 7: travel distance per episode]({FIG7_PNG})", ""]
    return out


def _sweep(aggs: dict, sweep: Sequence[Condition], have_plot: bool) -> list[str]:
    if not sweep:
        return []
    out = [
        "## Safe lane-changing rate vs the planner's recklessness (offline planner)",
        "",
        "Recklessness = the probability that the emulated LVLM asks for a lane change "
        "although the target-lane gap is below 5 m (the paper could not control this with "
        "GPT-4o). Safe-LC rate [%] with its Wilson 95 % CI, and successes.",
        "",
    ]
    methods = [m for m in METHODS if any((c.name, m) in aggs for c in sweep)]
    out.append(
        _row(
            "recklessness",
            *[f"{METHOD_NAMES[m]} safe LC" for m in methods],
            *[f"{METHOD_NAMES[m]} success" for m in methods],
        )
    )
    out.append("|---:|" + "---:|" * (2 * len(methods)))
    for c in sorted(sweep, key=lambda c: c.recklessness):
        cells = []
        for m in methods:
            a = aggs.get((c.name, m))
            if a is None or math.isnan(a["safe_lc"].estimate):
                cells.append("–")
            else:
                cells.append(f"{_pct(a['safe_lc'])} {_pct_ci(a['safe_lc'])}")
        for m in methods:
            a = aggs.get((c.name, m))
            cells.append("–" if a is None else _frac(a["success_k"], a["episodes"]))
        out.append(_row(f"{c.recklessness:g}", *cells))
    out.append("")
    if have_plot:
        out += [f"![safe-LC rate vs recklessness]({SWEEP_PNG})", ""]
    return out


def _extended(aggs: dict, conditions: Sequence[Condition]) -> list[str]:
    out = [
        "## All metrics, per condition and method",
        "",
        "Safety. Rates with Wilson 95 % CIs; counts are totals over the episodes.",
        "",
        _row(
            "condition",
            "method",
            "episodes",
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
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    keys = [(c.name, m) for c in conditions for m in METHODS if (c.name, m) in aggs]
    for cond, m in keys:
        a = aggs[(cond, m)]
        mpcb = m == "mpcbuilder"
        out.append(
            _row(
                f"`{cond}`",
                METHOD_NAMES[m],
                a["episodes"],
                _frac(a["success_k"], a["episodes"]),
                _pct_ci(a["success"]),
                a["collisions"],
                a["offroad"],
                a["lane_change_decisions"],
                _pct(a["unsafe_at_decision"]),
                a["reckless_decisions"],
                a["lane_changes_executed"],
                _pct(a["safe_lc"]),
                _pct_ci(a["safe_lc"]),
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
        _row(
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
            _row(
                f"`{cond}`",
                METHOD_NAMES[m],
                a["planning_steps"],
                _mean_ci(a["travel_distance"], 0),
                _mean_ci(a["mean_speed"], 2),
                _mean_ci(a["rms_jerk"], 1),
                _num(a["min_ttc"]),
                _num(a["median_min_ttc"]),
                a["planner_fallbacks"],
                _num(a["latency_p50"]),
                _num(a["latency_p99"]),
            )
        )
    return out + [""]


def _episodes(groups: dict, conditions: Sequence[Condition]) -> list[str]:
    out = [
        "## Episodes",
        "",
        _row(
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
                gaps = [_inf(e["min_gap"]) for e in r["lane_change_events"]]
                fate = (
                    "yes"
                    if r["success"]
                    else ("collision" if r["collision"] else ("off-road" if r["offroad"] else "no"))
                )
                out.append(
                    _row(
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
                        _num(_inf(r["min_ttc_s"])),
                        _num(min(gaps), 1) if gaps else "–",
                    )
                )
    return out + [""]


def _definitions(steps_label: str) -> list[str]:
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
        "step answering LANE_LEFT or LANE_RIGHT (every such answer counts, a repeated one "
        "included).",
        "- **Lane change executed**: the ego, settled (|y − y_lane| ≤ 0.5 m) in one lane, "
        "becomes settled in another. Its window runs from the last settled step in the old "
        "lane to the first settled step in the new one.",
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
        "- **RMS jerk**: of the applied acceleration's finite differences.",
        "- **Planner failures**: planning steps where the planner fell back to keeping the "
        "current task (timeout, unparsable answer); never for the offline planner.",
        "",
    ]


# -- plots ---------------------------------------------------------------------------------


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _plot_fig7(groups: dict, path: Path) -> bool:
    with_g, without_g = groups.get(("main", "mpcbuilder")), groups.get(("no_iocp", "mpcbuilder"))
    if not with_g or not without_g or not with_g["rows"] or not without_g["rows"]:
        return False
    a = {r["seed"]: r["travel_distance_m"] for r in with_g["rows"]}
    b = {r["seed"]: r["travel_distance_m"] for r in without_g["rows"]}
    seeds = sorted(set(a) | set(b))
    x = np.arange(len(seeds))
    plt = _plt()
    fig, ax = plt.subplots(figsize=(max(6.0, 0.35 * len(seeds) + 2), 3.6))
    ax.bar(x - 0.2, [a.get(s, np.nan) for s in seeds], 0.4, label="with iOCP", color="tab:blue")
    ax.bar(
        x + 0.2, [b.get(s, np.nan) for s in seeds], 0.4, label="without iOCP", color="tab:orange"
    )
    for vals, color, what in ((a, "tab:blue", "with"), (b, "tab:orange", "without")):
        mean = np.mean(list(vals.values()))
        ax.axhline(mean, color=color, ls="--", lw=1, label=f"mean {what}: {mean:.0f} m")
    ax.set_xticks(x, [str(s) for s in seeds], rotation=90, fontsize=7)
    ax.set_xlim(-0.6, len(seeds) - 0.4)
    ax.set_xlabel("episode seed")
    ax.set_ylabel("travel distance [m]")
    ax.set_title("LVLM-MPCBuilder: travel distance per episode, with and without iOCP", fontsize=10)
    ax.legend(fontsize=7, loc="lower right", ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def _plot_safety(aggs: dict, conditions: Sequence[Condition], path: Path) -> bool:
    conds = [c for c in conditions if c.name in ("main", "no_safety")]
    methods = [
        m for m in ("pid", "direct", "mpcbuilder") if any((c.name, m) in aggs for c in conds)
    ]
    if not methods:
        return False
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6))
    x = np.arange(len(methods))
    width = 0.8 / max(1, len(conds))
    for ax, field, title in (
        (axes[0], "success", "success rate"),
        (axes[1], "safe_lc", "safe lane-changing rate"),
    ):
        for i, c in enumerate(conds):
            est, lo, hi = [], [], []
            for m in methods:
                iv = aggs.get((c.name, m), {}).get(field, Interval(math.nan, math.nan, math.nan))
                est.append(100 * iv.estimate)
                lo.append(100 * (iv.estimate - iv.low))
                hi.append(100 * (iv.high - iv.estimate))
            ax.bar(
                x + (i - (len(conds) - 1) / 2) * width,
                est,
                width,
                yerr=[lo, hi],
                capsize=3,
                label=f"ours, {c.name}",
            )
        ref_field = {"success": "success", "safe_lc": "safe_lc_pct"}[field]
        ref = []
        for m in methods:
            v = PAPER["table2"][m][ref_field]
            ref.append(100 * v[0] / v[1] if isinstance(v, tuple) else v)
        # Table II is the main condition: mark it over that bar.
        main_at = next((i for i, c in enumerate(conds) if c.name == "main"), 0)
        ax.scatter(
            x + (main_at - (len(conds) - 1) / 2) * width,
            ref,
            marker="x",
            color="black",
            zorder=3,
            label="paper, Table II (main)",
        )
        ax.set_xticks(x, [METHOD_NAMES[m] for m in methods], fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_ylabel("%")
        ax.set_title(title + " (95 % Wilson CI)")
    axes[1].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def _plot_sweep(aggs: dict, sweep: Sequence[Condition], path: Path) -> bool:
    if not sweep:
        return False
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6))
    pts = sorted(sweep, key=lambda c: c.recklessness)
    for m in ("pid", "direct", "mpcbuilder"):
        cs = [c for c in pts if (c.name, m) in aggs]
        if not cs:
            continue
        r = [c.recklessness for c in cs]
        for ax, field in ((axes[0], "safe_lc"), (axes[1], "success")):
            ivs = [aggs[(c.name, m)][field] for c in cs]
            est = [100 * iv.estimate for iv in ivs]
            ax.plot(r, est, marker="o", label=METHOD_NAMES[m])
            ax.fill_between(
                r, [100 * iv.low for iv in ivs], [100 * iv.high for iv in ivs], alpha=0.15
            )
    for ax, title in ((axes[0], "safe lane-changing rate"), (axes[1], "success rate")):
        ax.set_xlim(-0.05, 1.05)
        ax.set_xlabel("planner recklessness")
        ax.set_ylabel("%")
        ax.set_ylim(0, 105)
        ax.set_title(title + " (95 % Wilson CI)")
    axes[0].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


# -- the report ----------------------------------------------------------------------------


def render_report(
    specs: Sequence[EpisodeSpec],
    rows: dict[str, dict[str, Any]],
    conditions: Sequence[Condition],
    meta: dict[str, Any],
    plots: dict[str, bool] | None = None,
) -> str:
    """The report's Markdown text.

    Args:
      specs: the requested episodes.
      rows: key -> JSONL row (missing keys are reported as missing).
      conditions: the conditions run, in report order.
      meta: ``seeds``, ``max_steps``, ``planner`` (a description), ``num_samples``, and
        optionally ``compare``: run label -> method -> rows of other runs to show next
        to this one (:func:`benchmarks.experiment.planner_report.comparison_section`).
      plots: which plots exist (file name -> bool).
    """
    plots = plots or {}
    groups = group_rows(specs, rows)
    aggs = {k: aggregate(g["rows"]) for k, g in groups.items() if g["rows"]}
    seeds = list(meta["seeds"])
    steps = meta.get("max_steps")
    steps_label = (
        "50 s (1000 control steps)"
        if steps is None
        else (f"{steps} control steps ({steps * 0.05:g} s of the paper's 50 s)")
    )
    expected = len({s.key for s in specs})
    have = len({s.key for s in specs if s.key in rows})
    codes = sorted({rows[s.key].get("code", "") for s in specs if s.key in rows})
    sweep = [c for c in conditions if c.name.startswith("reckless_")]
    paper_seeds = tuple(seeds) == SEEDS
    out = [
        "# LVLM-MPCBuilder: the paper's experiment (Section V) reproduced",
        "",
        "Reference: the paper's Tables II and III and Fig. 7. **Ours** are measured by "
        "`benchmarks/paper_table.py`; **Paper** values are the published ones, shown for "
        "comparison only. Our planner is " + meta["planner"] + ", not the paper's GPT-4o, "
        "so the numbers are expected to differ; the *pattern* across methods is the claim "
        "under test.",
        "",
        f"- Episodes: {steps_label}; MPPI K = {meta['num_samples']}, N = 20, Δτ = 0.05 s; "
        "n_max = 50; 30 control steps per plan (MPC), 1 Hz planning (PID).",
        f"- Seeds ({len(seeds)}{', the paper-sized set' if paper_seeds else ''}): "
        + ", ".join(str(s) for s in seeds)
        + " (written in `benchmarks/experiment/seeds.py`).",
        "- Conditions: " + "; ".join(f"`{c.name}` — {c.title}" for c in conditions) + ".",
        f"- Episodes in this report: {have} of {expected}"
        + ("" if have == expected else " — **incomplete: rerun to resume**")
        + ".",
        f"- Code fingerprint of the rows: {', '.join(codes) if codes else '–'}"
        + (" — **rows from different code versions are mixed**" if len(codes) > 1 else "")
        + ".",
        "",
    ]
    if steps is not None:
        out += [
            f"> **Short episodes.** Each episode ran {steps_label}: success means no "
            "collision within that time, and every count covers only that time. These "
            "numbers check the pipeline; they are not the paper's experiment.",
            "",
        ]
    out += _table2(aggs, len(seeds))
    if plots.get(SAFETY_PNG):
        out += [f"![success and safe-LC rate per method]({SAFETY_PNG})", ""]
    out += planner_section(groups)
    out += menu_section(groups)
    mine = {m: groups[("main", m)]["rows"] for m in METHODS if ("main", m) in groups}
    out += comparison_section(mine, meta.get("compare") or {}, PAPER["table2"])
    if any(c.name == "no_safety" for c in conditions):
        out += _table3(aggs)
    if any(c.name == "no_iocp" for c in conditions):
        out += _fig7(groups, aggs, plots.get(FIG7_PNG, False))
    out += _sweep(aggs, sweep, plots.get(SWEEP_PNG, False))
    out += _extended(aggs, conditions)
    out += _definitions(steps_label)
    out += _episodes(groups, conditions)
    out += _timing(aggs, conditions)
    return "\n".join(out).rstrip() + "\n"


def _timing(aggs: dict, conditions: Sequence[Condition]) -> list[str]:
    out = [
        "## Compute",
        "",
        "Summed over the episodes of each group (from the rows, so a resumed run reports "
        "the same); wall time per episode includes the steps that compiled a new MPC "
        "structure.",
        "",
        _row(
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
                _row(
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


def write_report(
    out_dir: str | Path,
    specs: Sequence[EpisodeSpec],
    rows: dict[str, dict[str, Any]],
    conditions: Sequence[Condition],
    meta: dict[str, Any],
) -> Path:
    """Write ``report.md`` and the plots into ``out_dir``.

    Returns:
      The report's path.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    groups = group_rows(specs, rows)
    aggs = {k: aggregate(g["rows"]) for k, g in groups.items() if g["rows"]}
    sweep = [c for c in conditions if c.name.startswith("reckless_")]
    plots = {
        SAFETY_PNG: _plot_safety(aggs, conditions, out_dir / SAFETY_PNG),
        FIG7_PNG: _plot_fig7(groups, out_dir / FIG7_PNG),
        SWEEP_PNG: _plot_sweep(aggs, sweep, out_dir / SWEEP_PNG),
    }
    path = out_dir / "report.md"
    path.write_text(render_report(specs, rows, conditions, meta, plots))
    return path
