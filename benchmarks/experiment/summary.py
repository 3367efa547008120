"""What ``paper_table.py`` says about a run besides the report: the planner in words, the
other runs it is compared with (``--compare``), and a headline per method for the terminal.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from benchmarks.experiment.conditions import METHOD_NAMES, METHODS, EpisodeSpec
from benchmarks.experiment.planner_choice import PlannerChoice
from benchmarks.experiment.records import load_rows

__all__ = ["comparisons", "planner_description", "print_headline"]


def planner_description(choice: PlannerChoice) -> str:
    """The planner in words, for the report's header."""
    if choice.kind == "offline":
        from planner.hurried import DEFAULT_RECKLESSNESS

        with_, without = DEFAULT_RECKLESSNESS[True], DEFAULT_RECKLESSNESS[False]
        return (
            "the offline emulation of a hurried LVLM (`planner.hurried`; recklessness "
            f"{with_:g} with the safety instruction, {without:g} without)"
        )
    vision = "image + text" if choice.vision else "text only"
    if choice.kind == "openai":
        return f"`{choice.model}` at {choice.base_url} ({vision})"
    if choice.kind == "local":
        return (
            f"`{choice.model}` on a local llama.cpp server ({vision}; the simulator waits "
            "for every decision, as in the paper)"
        )
    return f"a replay of `{choice.model}` recordings ({vision})"


def comparisons(
    dirs: Sequence[str | Path], steps: int | None
) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """Other runs' main-condition rows with this run's episode length: label -> method
    -> rows (``--compare``)."""
    from benchmarks.experiment.planner_report import planner_label

    out: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for d in dirs:
        path = Path(d) / "episodes.jsonl"
        if not path.is_file():
            sys.exit(f"--compare {d}: no episodes.jsonl there")
        for row in load_rows(path).values():
            if row.get("condition") != "main" or row.get("max_steps") != steps:
                continue
            label = f"{planner_label(row['planner'])}, `{d}`"
            out.setdefault(label, {}).setdefault(row["method"], []).append(row)
    return out


def print_headline(
    specs: Sequence[EpisodeSpec],
    rows: dict[str, dict[str, Any]],
    failures: dict[str, dict[str, Any]],
) -> None:
    """One line per method of the main condition, with its failed episodes, on stderr."""
    for method in METHODS:
        main = [s for s in specs if s.condition == "main" and s.method == method]
        mine = [rows[s.key] for s in main if s.key in rows]
        n_failed = sum(s.key in failures for s in main)
        if not mine:
            if n_failed:
                print(f"  {METHOD_NAMES[method]:>16}: {n_failed} FAILED", file=sys.stderr)
            continue
        ok = sum(r["success"] for r in mine)
        lc = sum(r["lane_changes_executed"] for r in mine)
        safe = sum(r["safe_lane_changes"] for r in mine)
        rate = f"{100 * safe / lc:.1f} %" if lc else "–"
        print(
            f"  {METHOD_NAMES[method]:>16}: success {ok}/{len(mine)}, safe LC {rate} ({safe}/{lc})"
            + (f", {n_failed} FAILED" if n_failed else ""),
            file=sys.stderr,
        )
