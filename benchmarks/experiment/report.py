"""The Markdown report and its plots, from the per-episode rows: the one entry point.

Everything here is a pure function of the rows (sorted by seed before any statistic), so the
same JSONL gives the same report byte for byte, whichever backend, worker or order produced
the rows. The paper's numbers appear only in :data:`PAPER`, as labelled reference values
next to ours; nothing of ours is ever taken from there. The sections live in
:mod:`~benchmarks.experiment.paper_tables` (the paper's tables),
:mod:`~benchmarks.experiment.sections` (ours), :mod:`~benchmarks.experiment.planner_report`
(the planner's), the numbers in :mod:`~benchmarks.experiment.aggregate`, the plots in
:mod:`~benchmarks.experiment.plots`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from benchmarks.experiment.aggregate import aggregate, group_rows
from benchmarks.experiment.conditions import METHOD_NAMES, METHODS, Condition, EpisodeSpec
from benchmarks.experiment.lane_change_safety import unsafe_lane_changes
from benchmarks.experiment.options_report import options_section
from benchmarks.experiment.paper_tables import fig7, sweep_table, table2, table3
from benchmarks.experiment.paper_values import PAPER
from benchmarks.experiment.planner_report import (
    comparison_section,
    menu_section,
    planner_section,
)
from benchmarks.experiment.plots import (
    FIG7_PNG,
    SAFETY_PNG,
    SWEEP_PNG,
    plot_fig7,
    plot_safety,
    plot_sweep,
)
from benchmarks.experiment.sections import (
    all_metrics,
    compute,
    definitions,
    episodes,
    failed_episodes,
    metric_choices,
    near_misses,
)
from benchmarks.experiment.seeds import SEEDS

__all__ = ["PAPER", "aggregate", "group_rows", "render_report", "write_report"]


def render_report(
    specs: Sequence[EpisodeSpec],
    rows: dict[str, dict[str, Any]],
    conditions: Sequence[Condition],
    meta: dict[str, Any],
    plots: dict[str, bool] | None = None,
    failures: dict[str, dict[str, Any]] | None = None,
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
      failures: key -> failure record of the episodes that failed every attempt
        (:func:`benchmarks.experiment.records.load_records`); they are counted, per
        condition and method, and listed.
    """
    plots = plots or {}
    failures = {k: f for k, f in (failures or {}).items() if k not in rows}
    groups = group_rows(specs, rows, failures)
    aggs = {k: aggregate(g["rows"]) for k, g in groups.items() if g["rows"]}
    failed = {k: len(g["failed"]) for k, g in groups.items()}
    seeds = list(meta["seeds"])
    steps = meta.get("max_steps")
    steps_label = (
        "50 s (1000 control steps)"
        if steps is None
        else (f"{steps} control steps ({steps * 0.05:g} s of the paper's 50 s)")
    )
    expected = len({s.key for s in specs})
    have = len({s.key for s in specs if s.key in rows})
    n_failed = len({s.key for s in specs if s.key in failures})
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
        + ("" if meta.get("trig", "xla") == "xla" else f"the bicycle's sin/cos {meta['trig']}; ")
        + "n_max = 100 (the paper: 50) with the lesser-evil rule unless a condition says "
        "otherwise; 30 control steps per plan (MPC), 1 Hz planning (PID).",
        f"- Seeds ({len(seeds)}{', the paper-sized set' if paper_seeds else ''}): "
        + _seed_list(seeds)
        + " (written in `benchmarks/experiment/seeds.py`).",
        "- Engine: " + _engines(specs) + ".",
        "- Conditions: " + "; ".join(f"`{c.name}` — {c.title}" for c in conditions) + ".",
        f"- Episodes in this report: {have} of {expected}"
        + (
            f"; **{n_failed} failed** every attempt (see *Failed episodes*; in no count)"
            if n_failed
            else ""
        )
        + ("" if have + n_failed == expected else " — **incomplete: rerun to resume**")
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
    out += table2(aggs, len(seeds), failed)
    if plots.get(SAFETY_PNG):
        out += [f"![success and safe-LC rate per method]({SAFETY_PNG})", ""]
    out += planner_section(groups)
    out += menu_section(groups)
    out += options_section(groups, conditions)
    mine = {m: groups[("main", m)]["rows"] for m in METHODS if ("main", m) in groups}
    out += comparison_section(mine, meta.get("compare") or {}, PAPER["table2"])
    if any(c.name == "no_safety" for c in conditions):
        out += table3(aggs)
    if any(c.name == "no_iocp" for c in conditions):
        out += fig7(groups, aggs, plots.get(FIG7_PNG, False))
    out += sweep_table(aggs, sweep, plots.get(SWEEP_PNG, False))
    out += all_metrics(aggs, conditions, failed)
    out += metric_choices(aggs, conditions)
    out += near_misses(aggs, conditions)
    out += unsafe_lane_changes(groups, conditions)
    out += definitions(steps_label)
    out += episodes(groups, conditions)
    out += failed_episodes(groups, conditions)
    out += compute(aggs, conditions)
    return "\n".join(out).rstrip() + "\n"


def write_report(
    out_dir: str | Path,
    specs: Sequence[EpisodeSpec],
    rows: dict[str, dict[str, Any]],
    conditions: Sequence[Condition],
    meta: dict[str, Any],
    failures: dict[str, dict[str, Any]] | None = None,
) -> Path:
    """Write ``report.md`` and the plots into ``out_dir`` (arguments: :func:`render_report`).

    Returns:
      The report's path.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    groups = group_rows(specs, rows)
    aggs = {k: aggregate(g["rows"]) for k, g in groups.items() if g["rows"]}
    sweep = [c for c in conditions if c.name.startswith("reckless_")]
    plots = {
        SAFETY_PNG: plot_safety(aggs, conditions, out_dir / SAFETY_PNG),
        FIG7_PNG: plot_fig7(groups, out_dir / FIG7_PNG),
        SWEEP_PNG: plot_sweep(aggs, sweep, out_dir / SWEEP_PNG),
    }
    path = out_dir / "report.md"
    path.write_text(render_report(specs, rows, conditions, meta, plots, failures))
    return path


def _seed_list(seeds: list[int]) -> str:
    """The seeds, as a range when they are one (a run at scale has thousands)."""
    if len(seeds) > 12 and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]} .. {seeds[-1]}"
    return ", ".join(str(s) for s in seeds)


def _engines(specs: Sequence[EpisodeSpec]) -> str:
    """Which loop ran which methods (``paper_table.py --engine``)."""
    names = {
        "highway-env": "the highway-env loop",
        "jax": "the in-graph JAX loop (`mpcbuilder.driving.closed_loop`, `--engine jax`)",
    }
    by_engine: dict[str, list[str]] = {}
    for s in specs:
        methods = by_engine.setdefault(s.engine, [])
        if METHOD_NAMES[s.method] not in methods:
            methods.append(METHOD_NAMES[s.method])
    return "; ".join(f"{', '.join(m)} on {names[e]}" for e, m in by_engine.items())
