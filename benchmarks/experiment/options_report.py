"""The controller's options against the main condition, episode by episode: what an
option of the ACC, of MPPI, of the switcher or of the abort test (``measured_braking``,
``ess_floor``, ``no_self_iocp``, ``abort_solved``, ``braking_abort``, ``target_lane_abort``,
``iocp_margin``, and Table I's ACC, ``literal_braking_leader``) changes on the same seeds,
the same scenes and the same planner.

A paired view, because two conditions on the same seeds share their traffic: an
episode's collision either stays, goes or appears, and the difference of the travel
distances is taken seed by seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from benchmarks.experiment.conditions import MAIN, METHOD_NAMES, METHODS, Condition
from benchmarks.experiment.identity import resolve_acc, resolve_options
from benchmarks.experiment.markdown import mean_ci, row
from benchmarks.experiment.stats import bootstrap_ci, wilson

__all__ = ["option_conditions", "options_section"]


def option_conditions(conditions: Sequence[Condition]) -> list[Condition]:
    """The conditions that change a controller option and nothing else of ``main``, or
    take Table I's ACC alone (``literal_braking_leader``: a constant-speed leader)."""
    fields = (
        "predict_leader_braking",
        "min_ess",
        "mppi_iterations",
        "self_iocp",
        "abort_solves_keep",
        "abort_only_for_target_lane",
        "task_lane_leader",
    )
    return [
        c
        for c in conditions
        if (
            c.literal in (MAIN.literal, ("braking_leader",)) and resolve_acc(c) != resolve_acc(MAIN)
        )
        or (c.literal == MAIN.literal and resolve_options(c) != resolve_options(MAIN))
        or any(getattr(c, f) != getattr(MAIN, f) for f in fields)
    ]


def _by_seed(group: dict[str, Any] | None) -> dict[int, dict[str, Any]]:
    return {} if not group else {r["seed"]: r for r in group["rows"]}


def _unsafe_bound(rows: Sequence[dict[str, Any]]) -> str:
    executed = sum(r["lane_changes_executed"] for r in rows)
    unsafe = executed - sum(r["safe_lane_changes"] for r in rows)
    if not executed:
        return "–"
    return f"{unsafe}/{executed} (≤ {100 * wilson(unsafe, executed).high:.2g} %)"


def options_section(groups: dict, conditions: Sequence[Condition]) -> list[str]:
    """The paired comparison of every option condition with ``main`` (none run: no lines)."""
    options = option_conditions(conditions)
    lines = []
    for method in METHODS:
        main = _by_seed(groups.get(("main", method)))
        for option in options:
            other = _by_seed(groups.get((option.name, method)))
            seeds = sorted(set(main) & set(other))
            if seeds:
                lines.append(
                    _paired_row(method, option, [main[s] for s in seeds], [other[s] for s in seeds])
                )
    if not lines:
        return []
    return [
        "## Controller options against `main`, paired by seed",
        "",
        "Each option is run on the seeds of `main` (the same scenes and planner): the "
        "collisions are counted per episode, *gone* in `main` only, *new* in the option "
        "only. Unsafe lane changes: unsafe / executed with the Wilson 95 % upper bound of "
        "the unsafe rate. The distance difference is option − main, seed by seed, with its "
        "bootstrap 95 % interval.",
        "",
        row(
            "Method",
            "Option",
            "Seeds",
            "Collisions main → option",
            "Gone / new",
            "Off-road main → option",
            "Unsafe LCs main → option",
            "Distance difference [m]",
            "Seeds colliding with the option",
        ),
        "|---|---|---:|---:|---:|---:|---:|---:|---|",
        *lines,
        "",
        *[f"- `{c.name}`: {c.title}." for c in options],
        "",
    ]


def _paired_row(method: str, option: Condition, a: list[dict], b: list[dict]) -> str:
    pairs = list(zip(a, b, strict=True))
    gone = sum(x["collision"] and not y["collision"] for x, y in pairs)
    new = sum(y["collision"] and not x["collision"] for x, y in pairs)
    diff = bootstrap_ci([y["travel_distance_m"] - x["travel_distance_m"] for x, y in pairs])
    crashed = [str(y["seed"]) for y in b if y["collision"]]
    return row(
        METHOD_NAMES[method],
        f"`{option.name}`",
        len(pairs),
        f"{sum(x['collision'] for x in a)} → {sum(y['collision'] for y in b)}",
        f"{gone} / {new}",
        f"{sum(x['offroad'] for x in a)} → {sum(y['offroad'] for y in b)}",
        f"{_unsafe_bound(a)} → {_unsafe_bound(b)}",
        mean_ci(diff, 1),
        ", ".join(crashed) or "none",
    )
