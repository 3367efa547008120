"""Does an in-graph episode depend on the batch it runs in? One seed alone and in company.

    python -m benchmarks.batch_dependence --seed 1090 --condition braking_leader \\
        --company 1064-1095 --steps 60

runs the experiment's in-graph loop (:mod:`mpcbuilder.driving.closed_loop`) for ``--seed``
alone (B = 1) and inside the batch ``--company`` (which must contain it), with both
solve schedules in company, and prints, for each run against B = 1: the first step whose
input differs, the largest input difference up to some steps, and whether the episode
crashed. The random numbers are the episode's own in every run
(``docs/design/closed_loop.md``); what differs is the program XLA compiles per batch size.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["divergence", "main", "parse_seeds"]


def parse_seeds(text: str) -> list[int]:
    """``"1064-1095"`` or ``"1041,1090,1085"`` as a list of seeds."""
    out: list[int] = []
    for part in text.split(","):
        lo, sep, hi = part.partition("-")
        if sep:
            if int(hi) < int(lo):
                raise ValueError(f"empty seed range {part!r}")
            out += range(int(lo), int(hi) + 1)
        else:
            out.append(int(lo))
    return out


def divergence(u: np.ndarray, base: np.ndarray, marks: Sequence[int]) -> dict[str, Any]:
    """How the inputs ``u`` (steps × n_u) part from ``base``: the first step with any
    difference (None: bit-equal) and the largest difference over the first ``m`` steps,
    over the steps both have (an episode that crashed has fewer)."""
    n = min(len(u), len(base))
    d = np.abs(np.asarray(u[:n], np.float64) - np.asarray(base[:n], np.float64)).max(axis=1)
    differs = np.flatnonzero(d > 0)
    return {
        "first_step": int(differs[0]) if len(differs) else None,
        "max_by": {m: float(d[:m].max()) for m in marks if m <= len(d)},
    }


def _run(seed: int, company: list[int], condition: str, steps: int) -> list[tuple[str, Any, bool]]:
    """``(name, inputs of seed, crashed)`` for B = 1 and for ``company`` in both schedules."""
    from benchmarks.experiment.conditions import CONDITIONS, episode_specs
    from benchmarks.experiment.factories import make_builder, make_planner
    from benchmarks.experiment.jax_engine import JaxEngine

    (spec,) = episode_specs([CONDITIONS[condition]], [seed], methods=("mpcbuilder",))
    results = []
    for name, seeds, schedule in (
        ("B = 1", [seed], "gather"),
        (f"B = {len(company)}, gather", company, "gather"),
        (f"B = {len(company)}, select", company, "select"),
    ):
        engine = JaxEngine(make_builder(spec), make_planner(spec), steps=steps, schedule=schedule)
        logs, _, _ = engine.logs(seeds)
        log = logs[seeds.index(seed)]
        results.append((name, np.asarray(log.u), bool(log.crashed)))
    return results


def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--company", type=parse_seeds, required=True, help="e.g. 1064-1095")
    p.add_argument("--condition", default="main")
    p.add_argument("--steps", type=int, default=60)
    args = p.parse_args(argv)
    if args.seed not in args.company:
        p.error(f"--company must contain --seed {args.seed}")
    runs = _run(args.seed, args.company, args.condition, args.steps)
    base = runs[0][1]
    marks = sorted({m for m in (2, 5, 10, 20, 40, args.steps) if m <= args.steps})
    print(f"seed {args.seed}, condition {args.condition}, {args.steps} steps; inputs against B = 1")
    for name, u, crashed in runs:
        d = divergence(u, base, marks)
        by = ", ".join(f"{m}: {v:.2g}" for m, v in d["max_by"].items())
        first = (
            "bit-equal" if d["first_step"] is None else f"first differs at step {d['first_step']}"
        )
        print(f"  {name:18s} crashed={crashed!s:5s} {first}; max |du| by step {by}")


if __name__ == "__main__":
    main()
