"""The tables of :mod:`benchmarks.iocp_trace`: how infeasible requests ended, and two runs
compared on the same seeds (assisted, rejected, collisions, safe lane changes, near misses,
and the paired travel-distance difference with its bootstrap interval).
"""

from __future__ import annotations

import collections
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: The classes, in the order the classification tries them.
CLASSES = (
    "assisted",
    "superseded",
    "other constraint",
    "gap not openable",
    "held back by the own-lane leader",
    "check stricter than safety",
    "iOCP too weak",
)


def table(episodes: Sequence[dict[str, Any]]) -> str:
    """The classification table (markdown) of the traced episodes."""
    requests = [r for e in episodes for r in e["requests"]]
    counts = collections.Counter(r["cls"] for r in requests)
    stats = collections.Counter()
    for e in episodes:
        stats.update({k: v for k, v in e["stats"].items() if isinstance(v, int)})
    lines = [
        f"{len(episodes)} episodes (seeds {min(e['seed'] for e in episodes)}–"
        f"{max(e['seed'] for e in episodes)}); the builder counted "
        f"{stats['lane_change_requests']} lane-change requests, {stats['assisted']} assisted, "
        f"{stats['rejected']} rejected; {len(requests)} were infeasible when made.",
        "",
        "| how it ended | requests | openable (proxy) | behind the own-lane leader "
        "| mean iOCP steps | last violation (median) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for cls in CLASSES:
        rs = [r for r in requests if r["cls"] == cls]
        if not rs:
            continue
        steps = [max((t["iocp_steps"] for t in r["trace"]), default=0) for r in rs]
        amounts = [r["trace"][-1]["amount"] for r in rs if r["trace"] and r["trace"][-1]["amount"]]
        n_open = sum(1 for r in rs if r["openable"])
        # traces recorded before the second proxy have no verdict: "–"
        behind = [r.get("openable_behind_leader") for r in rs]
        n_behind = "–" if None in behind else f"{sum(behind)}/{len(rs)}"
        lines.append(
            f"| {cls} | {counts[cls]} | {n_open}/{len(rs)} | {n_behind} | {np.mean(steps):.1f} | "
            f"{np.median(amounts) if amounts else float('nan'):.2f} m |"
        )
    return "\n".join(lines) + "\n"


def load(path: Path) -> list[dict[str, Any]]:
    with open(path / "requests.jsonl") as f:
        return [json.loads(line) for line in f if line.strip()]


def _summary(episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    from benchmarks.experiment.stats import wilson

    m = [e["metrics"] for e in episodes]
    executed = sum(x["lane_changes_executed"] for x in m)
    safe = sum(x["safe_lane_changes"] for x in m)
    iocp_gaps = [
        t["own_front_gap"]
        for e in episodes
        for r in e["requests"]
        for t in r["trace"]
        if t["status"] == "assisted" and t["own_front_gap"] is not None
    ]
    return {
        "assisted": sum(x["assisted"] for x in m),
        "rejected": sum(x["rejected"] for x in m),
        "collisions": sum(bool(x["collision"]) for x in m),
        "safe_lc": (safe, executed, wilson(safe, executed)),
        "min_front_gap": min(
            (x["min_front_gap_m"] for x in m if x["min_front_gap_m"]), default=None
        ),
        "min_ttc": min((x["min_ttc_s"] for x in m if x["min_ttc_s"]), default=None),
        "min_gap_iocp": min(iocp_gaps, default=None),
    }


def compare(base: Sequence[dict[str, Any]], other: Sequence[dict[str, Any]]) -> str:
    """Markdown: ``other`` against ``base`` on the same seeds, with paired intervals."""
    from benchmarks.experiment.stats import bootstrap_ci

    a = {e["seed"]: e for e in base}
    b = {e["seed"]: e for e in other}
    seeds = sorted(set(a) & set(b))
    sa, sb = _summary([a[s] for s in seeds]), _summary([b[s] for s in seeds])
    diff = [
        b[s]["metrics"]["travel_distance_m"] - a[s]["metrics"]["travel_distance_m"] for s in seeds
    ]
    d = bootstrap_ci(diff)

    def opts(e: dict[str, Any]) -> str:
        return ", ".join(f"{k}={v}" for k, v in e["options"].items()) or "defaults"

    def lc(x):
        k, n, w = x
        return f"{k}/{n} ({100 * w[0]:.1f} %, CI {100 * w[1]:.1f}–{100 * w[2]:.1f})"

    def num(x):
        return "–" if x is None else f"{x:.2f}"

    lines = [
        f"{len(seeds)} paired seeds. base: {opts(base[0])}; other: {opts(other[0])}.",
        "",
        "| | base | other |",
        "|---|---:|---:|",
        f"| assisted | {sa['assisted']} | {sb['assisted']} |",
        f"| rejected | {sa['rejected']} | {sb['rejected']} |",
        f"| collisions | {sa['collisions']} | {sb['collisions']} |",
        f"| safe lane changes | {lc(sa['safe_lc'])} | {lc(sb['safe_lc'])} |",
        f"| min own-lane bumper gap [m] | {num(sa['min_front_gap'])} "
        f"| {num(sb['min_front_gap'])} |",
        f"| ... during a switch's iOCP steps [m] | {num(sa['min_gap_iocp'])} "
        f"| {num(sb['min_gap_iocp'])} |",
        f"| min TTC [s] | {num(sa['min_ttc'])} | {num(sb['min_ttc'])} |",
        "",
        f"Travel distance, other − base, paired over seeds: {d[0]:+.1f} m "
        f"(bootstrap 95 % CI {d[1]:+.1f} to {d[2]:+.1f}).",
    ]
    return "\n".join(lines) + "\n"
