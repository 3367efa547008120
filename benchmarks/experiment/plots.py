"""The report's plots (matplotlib, headless): safety per method, Fig. 7, the sweep.

Each returns whether it drew anything (a plot without its data is not written).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from benchmarks.experiment.conditions import METHOD_NAMES, Condition
from benchmarks.experiment.paper_values import PAPER
from benchmarks.experiment.stats import Interval

__all__ = ["FIG7_PNG", "SAFETY_PNG", "SWEEP_PNG", "plot_fig7", "plot_safety", "plot_sweep"]

# Plot file names (relative to the report).
FIG7_PNG = "fig7_travel_distance.png"
SAFETY_PNG = "safety_by_method.png"
SWEEP_PNG = "recklessness_sweep.png"


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_fig7(groups: dict, path: Path) -> bool:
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


def plot_safety(aggs: dict, conditions: Sequence[Condition], path: Path) -> bool:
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


def plot_sweep(aggs: dict, sweep: Sequence[Condition], path: Path) -> bool:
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
