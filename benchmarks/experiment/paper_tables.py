"""The paper's tables and figure laid out like the paper's: ours next to its reference values.

Table II (the baselines), Table III (without the safety instruction), Fig. 7 (the iOCP
ablation) and the recklessness sweep (beyond the paper), each a list of Markdown lines.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from benchmarks.experiment.conditions import METHOD_NAMES, METHODS, Condition
from benchmarks.experiment.markdown import frac, mean_ci, pct, pct_ci, row, signed_frac
from benchmarks.experiment.paper_values import PAPER
from benchmarks.experiment.plots import FIG7_PNG, SWEEP_PNG
from benchmarks.experiment.stats import bootstrap_ci

__all__ = ["fig7", "sweep_table", "table2", "table3"]


def table2(
    aggs: dict[tuple[str, str], dict], seeds_n: int, failed: dict[tuple[str, str], int]
) -> list[str]:
    """Table II; ``failed``: failed episodes per group (a row of their own when any)."""
    show_failed = any(failed.get(("main", m)) for m in METHODS)
    out = [
        "## Table II — comparison with the baselines",
        "",
        "Condition `main`: safety instruction in the prompt, iOCP on. **Ours** and its 95 % "
        "interval (Wilson for rates, bootstrap over episodes for means) next to the "
        "**paper's** reference value (GPT-4o, 30 episodes of 50 s).",
        "",
        row("", "Ours", "Ours, 95 % CI", "Paper (reference)"),
        "|---|---:|---:|---:|",
    ]
    for method in ("pid", "direct", "mpcbuilder"):
        ref = PAPER["table2"][method]
        name = METHOD_NAMES[method] + (" (Proposed Method)" if method == "mpcbuilder" else "")
        out.append(row(f"**{name}**", "", "", ""))
        a = aggs.get(("main", method))
        n_failed = failed.get(("main", method), 0)
        if a is None:
            what = f"*(no episode finished: {n_failed} failed)*" if n_failed else "*(not run)*"
            out.append(row(what, "", "", ""))
            continue
        if show_failed:
            out.append(row("Episodes failed (not in any count below)", n_failed, "", "–"))
        out.append(
            row("No. of LVLM task planning steps", a["planning_steps"], "", ref["planning_steps"])
        )
        out.append(
            row(
                "No. of lane change decisions",
                a["lane_change_decisions"],
                "",
                ref["lane_change_decisions"],
            )
        )
        if method == "mpcbuilder":
            out.append(
                row(
                    "No. of lane changes assisted by MPC Builder",
                    a["assisted"],
                    "",
                    ref["assisted"],
                )
            )
            out.append(
                row(
                    "No. of lane changes rejected by MPC Builder",
                    a["rejected"],
                    "",
                    ref["rejected"],
                )
            )
        out.append(
            row(
                "Success rate",
                frac(a["success_k"], a["episodes"]),
                pct_ci(a["success"]) + " %",
                frac(*ref["success"]),
            )
        )
        out.append(
            row(
                "Safe lane-changing rate [%]",
                pct(a["safe_lc"]),
                pct_ci(a["safe_lc"]),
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
            f"({pct(a['unsafe_at_decision'])} %, 95 % CI {pct_ci(a['unsafe_at_decision'])}); "
            f"paper {k}/{n} ({100 * k / n:.1f} %, counted as assisted + rejected).",
        ]
    if seeds_n != 30:
        out += ["", f"*Ours ran {seeds_n} seeds, the paper 30: compare rates, not counts.*"]
    return out + [""]


def table3(aggs: dict[tuple[str, str], dict]) -> list[str]:
    out = [
        "## Table III — ablation: without the safety instruction in the prompt",
        "",
        "Differences `no_safety − main` (success in episodes, safe-LC rate in percentage "
        "points); the proposed method's three counts are absolute, as in the paper.",
        "",
        row("", "Ours", "Paper (reference)"),
        "|---|---:|---:|",
    ]
    for method in ("pid", "direct", "mpcbuilder"):
        ref = PAPER["table3"][method]
        name = METHOD_NAMES[method] + (" (Proposed Method)" if method == "mpcbuilder" else "")
        out.append(row(f"**{name}**", "", ""))
        a, b = aggs.get(("main", method)), aggs.get(("no_safety", method))
        if a is None or b is None:
            out.append(row("*(not run: needs `main` and `no_safety`)*", "", ""))
            continue
        if method == "mpcbuilder":
            out.append(
                row(
                    "No. of lane change decisions",
                    b["lane_change_decisions"],
                    ref["lane_change_decisions"],
                )
            )
            out.append(
                row("No. of lane changes assisted by MPC Builder", b["assisted"], ref["assisted"])
            )
            out.append(
                row("No. of lane changes rejected by MPC Builder", b["rejected"], ref["rejected"])
            )
        if a["episodes"] == b["episodes"]:
            d_success = signed_frac(b["success_k"] - a["success_k"], a["episodes"])
        else:
            d_success = f"{100 * (b['success'].estimate - a['success'].estimate):+.1f} %"
        out.append(row("Δsuccess rate", d_success, signed_frac(*ref["d_success"])))
        if math.isnan(a["safe_lc"].estimate) or math.isnan(b["safe_lc"].estimate):
            d_safe = "–"
        else:
            d_safe = f"{100 * (b['safe_lc'].estimate - a['safe_lc'].estimate):+.1f}"
        ref_safe = ref["d_safe_lc_pct"]
        out.append(
            row("Δsafe lane-changing rate [%]", d_safe, f"{ref_safe:+.1f}" if ref_safe else "0")
        )
    return out + [""]


def fig7(groups: dict, aggs: dict, have_plot: bool) -> list[str]:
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
        row("LVLM-MPCBuilder", "with iOCP (n_max = 100)", "without iOCP (n_max = 0)", "Paper"),
        "|---|---:|---:|---:|",
        row(
            "Mean travel distance [m], 95 % CI",
            mean_ci(a["travel_distance"], 0),
            mean_ci(b["travel_distance"], 0),
            "lower without iOCP (figure only)",
        ),
        row(
            "Paired difference with − without [m], 95 % CI",
            mean_ci(diff, 0) + f" ({len(common)} seed{'s' * (len(common) != 1)})",
            "",
            "",
        ),
        row(
            "Lane changes rejected",
            a["rejected"],
            b["rejected"],
            f"{ref['rejected_with_iocp']} with, {ref['rejected_without_iocp']} without",
        ),
        row("Lane changes assisted", a["assisted"], b["assisted"], ""),
        row(
            "Success rate",
            frac(a["success_k"], a["episodes"]),
            frac(b["success_k"], b["episodes"]),
            "",
        ),
        row("Safe lane-changing rate [%]", pct(a["safe_lc"]), pct(b["safe_lc"]), ""),
        "",
    ]
    if have_plot:
        out += [f"![Fig. 7: travel distance per episode]({FIG7_PNG})", ""]
    return out


def sweep_table(aggs: dict, sweep: Sequence[Condition], have_plot: bool) -> list[str]:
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
        row(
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
                cells.append(f"{pct(a['safe_lc'])} {pct_ci(a['safe_lc'])}")
        for m in methods:
            a = aggs.get((c.name, m))
            cells.append("–" if a is None else frac(a["success_k"], a["episodes"]))
        out.append(row(f"{c.recklessness:g}", *cells))
    out.append("")
    if have_plot:
        out += [f"![safe-LC rate vs recklessness]({SWEEP_PNG})", ""]
    return out
