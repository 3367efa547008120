"""The MPC methods' episodes on the in-graph engine, and what they measure against highway-env.

    python -m benchmarks.closed_loop --seeds 100 101 --steps 200          # a quick look
    python -m benchmarks.closed_loop --out /tmp/jax30                      # the 30 seeds
    python -m benchmarks.closed_loop --out /tmp/jax30 --compare /tmp/host  # against a
        # highway-env run of paper_table.py (its episodes.jsonl), same seeds and methods

Prints per method: episodes, successes, collisions, lane-change decisions (unsafe at
decision), executed and safe lane changes, assisted / rejected, mean distance, the offline
planner's reckless lane changes per too-small gap it drew for (``reckless_per_draw``, with
its Wilson 95 % interval: it should be the planner's recklessness), and the wall time per
batch with episodes per core-hour on this machine. ``--compare`` adds, per
method, the per-episode agreement on success and collision, and for each per-episode
count its paired difference with a two-sided sign-flip permutation test
(``docs/design/closed_loop.md``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.experiment.jax_engine import METHODS, JaxEngine
from benchmarks.experiment.seeds import SEEDS
from benchmarks.experiment.settings import default_workers
from benchmarks.experiment.stats import wilson

COUNTS = (
    "lane_change_decisions",
    "unsafe_lane_change_decisions",
    "lane_changes_executed",
    "safe_lane_changes",
    "assisted",
    "rejected",
    "lesser_evil",
    "reckless_decisions",
    "gap_draws",
    "travel_distance_m",
)


def _counts_in(rows: list[dict]) -> list[str]:
    """The :data:`COUNTS` every row has: rows written before a count existed (``gap_draws``)
    lack it, and a missing count is left out rather than read as zero."""
    return [k for k in COUNTS if all(k in r for r in rows)]


def summary(rows: list[dict]) -> dict:
    """The aggregate of one method's rows."""
    n = len(rows)
    out = {"episodes": n}
    out["successes"] = sum(bool(r["success"]) for r in rows)
    out["collisions"] = sum(bool(r["collision"]) for r in rows)
    for key in _counts_in(rows):
        out[key] = float(np.sum([r[key] for r in rows]))
    out["mean_distance_m"] = out.pop("travel_distance_m") / max(1, n)
    # the emulated planner's recklessness per too-small gap it met (it should be its
    # recklessness, whichever engine drives it), with a Wilson 95 % interval
    if "gap_draws" in out:
        rate = wilson(int(out["reckless_decisions"]), int(out["gap_draws"]))
        out["reckless_per_draw"] = list(rate)
    return out


def sign_flip_p(diff: np.ndarray, draws: int = 20000, seed: int = 0) -> float:
    """Two-sided p-value of a zero mean paired difference (sign-flip permutation test)."""
    diff = np.asarray(diff, float)
    if not np.any(diff):
        return 1.0
    rng = np.random.default_rng(seed)
    signs = rng.choice((-1.0, 1.0), size=(draws, diff.size))
    observed = abs(diff.mean())
    return float(
        (np.sum(np.abs((signs * diff).mean(axis=1)) >= observed - 1e-12) + 1) / (draws + 1)
    )


def compare(jax_rows: list[dict], host_rows: list[dict]) -> dict:
    """Per-episode agreement and paired tests of one method's two engines (same seeds)."""
    host = {r["seed"]: r for r in host_rows}
    pairs = [(r, host[r["seed"]]) for r in jax_rows if r["seed"] in host]
    if not pairs:
        raise SystemExit("no common seeds between the two runs")
    out = {
        "episodes": len(pairs),
        "success_agree": sum(a["success"] == b["success"] for a, b in pairs),
        "collision_agree": sum(a["collision"] == b["collision"] for a, b in pairs),
    }
    for key in _counts_in([r for pair in pairs for r in pair]):
        d = np.array([float(a[key]) - float(b[key]) for a, b in pairs])
        out[key] = {
            "jax": float(sum(a[key] for a, _ in pairs)),
            "highway_env": float(sum(b[key] for _, b in pairs)),
            "mean_diff": float(d.mean()),
            "p": sign_flip_p(d),
        }
    return out


def _host_rows(path: Path, method: str) -> list[dict]:
    file = path / "episodes.jsonl" if path.is_dir() else path
    rows = [json.loads(line) for line in file.read_text().splitlines() if line.strip()]
    picked = []
    for r in rows:
        m = r.get("metrics", r)
        if m.get("method") == method and r.get("condition", "main") in ("main", None):
            picked.append(m)
    return picked


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    ap.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    ap.add_argument("--batch", type=int, default=30, help="episodes per program (30)")
    ap.add_argument("--steps", type=int, default=None, help="control steps (default 1000)")
    ap.add_argument("--samples", type=int, default=1024, help="MPPI's K (1024)")
    ap.add_argument("--schedule", choices=("gather", "select"), default="gather")
    ap.add_argument(
        "--chunk", type=int, default=None, help="iOCP episodes per solve (default: iocp_chunk(K))"
    )
    ap.add_argument("--recklessness", type=float, default=None)
    ap.add_argument("--out", type=Path, default=None, help="write episodes.jsonl here")
    ap.add_argument("--compare", type=Path, default=None, help="a highway-env run's out dir")
    args = ap.parse_args(argv)
    if args.batch < 1:
        ap.error("--batch must be >= 1")
    results: dict = {}
    cores = default_workers()
    for method in args.methods:
        engine = JaxEngine.paper(
            method,
            recklessness=args.recklessness,
            num_samples=args.samples,
            steps=args.steps,
            schedule=args.schedule,
            chunk=args.chunk,
        )
        rows, walls = [], []
        batches = [args.seeds[i : i + args.batch] for i in range(0, len(args.seeds), args.batch)]
        for i, seeds in enumerate(batches):
            t0 = time.perf_counter()
            rows += engine.run(seeds)
            walls.append(time.perf_counter() - t0)
            print(
                f"{method}: batch {i + 1}/{len(batches)} ({len(seeds)} episodes) {walls[-1]:.1f} s",
                file=sys.stderr,
                flush=True,
            )
        agg = summary(rows)
        # the first batch compiles; a rate from it alone includes the compilation
        steady = walls[1:] if len(walls) > 1 else walls
        n_steady = sum(len(b) for b in batches[1:]) if len(walls) > 1 else len(batches[0])
        agg["wall_s"] = sum(walls)
        agg["episodes_per_core_hour"] = 3600.0 * n_steady / (sum(steady) * cores)
        agg["cores"] = cores
        agg["includes_compile"] = len(walls) == 1
        results[method] = {"summary": agg}
        if args.compare is not None:
            results[method]["compare"] = compare(rows, _host_rows(args.compare, method))
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            with open(args.out / "episodes.jsonl", "a") as f:
                for r in rows:
                    f.write(json.dumps(r) + "\n")
    print(json.dumps(results, indent=1, default=lambda x: None if not math.isfinite(x) else x))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
