"""The report's planner sections: what a language model decided, and runs side by side.

:func:`planner_section` describes the decisions of an LLM planner (a local model, an
endpoint or a replay of either): the commands it answered, its faults by kind, how often
it asked for an unsafe gap or for no lane at all, its latency and its tokens, with the
prompt-cache reuse the server reported. :func:`comparison_section` puts other runs (say,
the offline emulation on the same seeds) next to this one and the paper, method by
method, on the main condition. Both are pure functions of the JSONL rows.
"""

from __future__ import annotations

import collections
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from benchmarks.experiment.conditions import METHOD_NAMES, METHODS

__all__ = ["comparison_section", "menu_section", "planner_label", "planner_section"]


def _row(*cells: Any) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _pct(k: float, n: float) -> str:
    return f"{100 * k / n:.1f} %" if n else "–"


def planner_label(planner: Mapping[str, Any]) -> str:
    """A short name for a row's planner identity (``offline (recklessness 0.12)``,
    ``smollm2 (local)``, ...)."""
    kind = planner.get("kind")
    if kind == "offline":
        return f"offline emulation (recklessness {planner.get('recklessness', '?'):g})"
    return f"{planner.get('model')} ({kind})"


def _is_llm(rows: Sequence[Mapping[str, Any]]) -> bool:
    return any(r.get("planner", {}).get("kind") != "offline" for r in rows)


def planner_section(groups: Mapping[tuple[str, str], Mapping[str, Any]]) -> list[str]:
    """The LLM planner's decisions per condition and method (nothing for the offline
    emulation, whose decisions the recklessness sweep describes)."""
    lines: list[str] = []
    for (condition, method), group in groups.items():
        rows = group["rows"]
        if not rows or not _is_llm(rows):
            continue
        commands: collections.Counter[str] = collections.Counter()
        failures: collections.Counter[str] = collections.Counter()
        for r in rows:
            commands.update(r.get("planner_commands") or {})
            failures.update((r.get("planner_stats") or {}).get("failures") or {})
        steps = sum(r["planning_steps"] for r in rows)
        lc = sum(r["lane_change_decisions"] for r in rows)
        unsafe = sum(r["unsafe_lane_change_decisions"] for r in rows)
        refused = sum(r.get("refused", 0) for r in rows)
        prompt = sum(r.get("planner_prompt_tokens", 0) for r in rows)
        completion = sum(r.get("planner_completion_tokens", 0) for r in rows)
        cached = sum(r.get("planner_cached_tokens", 0) for r in rows)
        p50 = [r["planner_latency_ms"]["p50"] for r in rows if r.get("planner_latency_ms")]
        p99 = [r["planner_latency_ms"]["p99"] for r in rows if r.get("planner_latency_ms")]
        answered = sum(commands.values())
        spread = ", ".join(f"{c} {n} ({_pct(n, answered)})" for c, n in commands.most_common())
        faults = ", ".join(f"{k} {n}" for k, n in sorted(failures.items())) or "none"
        lines += [
            f"- **{METHOD_NAMES[method]}**, `{condition}` ({len(rows)} episodes, "
            f"{planner_label(rows[0]['planner'])}): {steps} planning steps; answered "
            f"{spread or 'nothing'}; faults (kept the current task): {faults}. "
            f"{lc} new lane-change decisions, {unsafe} of them unsafe at the moment of "
            f"decision ({_pct(unsafe, lc)}; a lane that does not exist counts as unsafe), "
            f"{refused} refused for want of a lane; "
            f"{sum(r.get('lane_change_continuations', 0) for r in rows)} repeats of a lane "
            "change in progress (continued, not counted as decisions). Latency per decision "
            f"p50 {np.median(p50) / 1e3:.1f} s (worst episode's p99 "
            f"{max(p99) / 1e3:.1f} s); tokens per decision {prompt / max(steps, 1):.0f} "
            f"prompt + {completion / max(steps, 1):.0f} completion, of the prompt "
            f"{_pct(cached, prompt)} served from the server's prompt cache."
            if p50
            else f"- **{METHOD_NAMES[method]}**, `{condition}`: {steps} planning steps."
        ]
    if not lines:
        return []
    return [
        "## The language model's decisions",
        "",
        "The simulator waits for every decision (the paper's setting): a slow model slows "
        "the run, not the car's clock.",
        "",
        *lines,
        "",
    ]


def menu_section(groups: Mapping[tuple[str, str], Mapping[str, Any]]) -> list[str]:
    """LVLM-MPCBuilder with the feasibility menu next to without it (the main condition),
    on the seeds both ran."""
    menu = groups.get(("menu", "mpcbuilder"), {}).get("rows") or []
    main = groups.get(("main", "mpcbuilder"), {}).get("rows") or []
    seeds = {r["seed"] for r in menu} & {r["seed"] for r in main}
    if not seeds:
        return []
    out = [
        "## Beyond the paper: the feasibility menu",
        "",
        "Before each decision MPC Builder checks every command the planner may give (one "
        "compiled call) and the prompt lists the verdicts; LVLM-MPCBuilder, same seeds "
        f"({len(seeds)}), with and without it.",
        "",
        _row(
            "",
            "LC decisions",
            "unsafe at decision",
            "assisted / rejected",
            "refused",
            "safe LC",
            "collisions",
            "travel [m]",
            "menu per decision",
        ),
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for label, rows in (("without the menu (`main`)", main), ("with the menu (`menu`)", menu)):
        rows = [r for r in rows if r["seed"] in seeds]
        decisions = sum(r["lane_change_decisions"] for r in rows)
        unsafe = sum(r["unsafe_lane_change_decisions"] for r in rows)
        lc = sum(r["lane_changes_executed"] for r in rows)
        safe = sum(r["safe_lane_changes"] for r in rows)
        menu_ms = [r["menu_latency_ms"]["p50"] for r in rows if r.get("menu_latency_ms")]
        out.append(
            _row(
                label,
                decisions,
                f"{unsafe} ({_pct(unsafe, decisions)})",
                f"{sum(r['assisted'] for r in rows)} / {sum(r['rejected'] for r in rows)}",
                sum(r.get("refused", 0) for r in rows),
                f"{safe}/{lc} ({_pct(safe, lc)})",
                sum(bool(r["collision"]) for r in rows),
                f"{np.mean([r['travel_distance_m'] for r in rows]):.0f}",
                f"{np.median(menu_ms):.2f} ms (p50)" if menu_ms else "–",
            )
        )
    return out + [""]


def _cells(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    n = len(rows)
    lc = sum(r["lane_changes_executed"] for r in rows)
    safe = sum(r["safe_lane_changes"] for r in rows)
    decisions = sum(r["lane_change_decisions"] for r in rows)
    unsafe = sum(r["unsafe_lane_change_decisions"] for r in rows)
    lat = [r["planner_latency_ms"]["p50"] for r in rows if r.get("planner_latency_ms")]
    steps = sum(r["planning_steps"] for r in rows)
    tokens = sum(r.get("planner_prompt_tokens", 0) for r in rows) / max(steps, 1)
    return [
        f"{sum(bool(r['success']) for r in rows)}/{n}",
        str(sum(bool(r["collision"]) for r in rows)),
        str(decisions),
        f"{unsafe} ({_pct(unsafe, decisions)})",
        f"{safe}/{lc} ({_pct(safe, lc)})",
        f"{sum(r['assisted'] for r in rows)} / {sum(r['rejected'] for r in rows)}",
        f"{np.median(lat) / 1e3:.2f} s" if lat and np.median(lat) >= 1 else "–",
        f"{tokens:.0f}" if tokens else "–",
    ]


def comparison_section(
    mine: Mapping[str, Sequence[Mapping[str, Any]]],
    others: Mapping[str, Mapping[str, Sequence[Mapping[str, Any]]]],
    paper: Mapping[str, Any],
) -> list[str]:
    """This run next to other runs and the paper, on the main condition.

    Args:
      mine: method -> this run's rows of the main condition.
      others: run label -> method -> that run's rows on the same seeds.
      paper: the paper's Table II values (``report.PAPER["table2"]``).
    """
    if not others:
        return []
    seeds = sorted({r["seed"] for rows in mine.values() for r in rows})
    out = [
        "## Planners side by side",
        "",
        f"The main condition on the same seeds ({', '.join(map(str, seeds))}), this run next "
        "to the other runs named with `--compare` and the paper's GPT-4o (30 episodes; its "
        "latency was not reported). Unsafe at decision: new lane-change decisions whose "
        "target-lane gap was below 5 m, or whose target lane does not exist.",
        "",
        _row(
            "method",
            "planner",
            "success",
            "collisions",
            "LC decisions",
            "unsafe at decision",
            "safe LC",
            "assisted / rejected",
            "planner p50",
            "prompt tokens / decision",
        ),
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for method in METHODS:
        if not mine.get(method):
            continue
        label = planner_label(mine[method][0]["planner"])
        out.append(_row(METHOD_NAMES[method], f"**{label}** (this run)", *_cells(mine[method])))
        for other, by_method in others.items():
            rows = [r for r in by_method.get(method, ()) if r["seed"] in seeds]
            if rows:
                out.append(_row("", other, *_cells(rows)))
        p = paper.get(method)
        if p:
            k, n = p["success"]
            both = f"{p['assisted']} / {p['rejected']}" if "assisted" in p else "–"
            out.append(
                _row(
                    "",
                    "paper (GPT-4o)",
                    f"{k}/{n}",
                    "–",
                    p["lane_change_decisions"],
                    "–",
                    f"{p['safe_lc_pct']:g} %",
                    both,
                    "–",
                    "–",
                )
            )
    out += [""]
    return out
