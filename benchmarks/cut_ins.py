"""How often the traffic cuts in ahead of the ego, per method: does it treat them alike?

highway-env's NPCs decide lane changes with MOBIL, which asks how hard the new follower
would have to brake. With ``ContinuousAction`` (the two MPC methods) the ego is a plain
``Vehicle`` without a target speed, and IDM's prediction of its braking is of order
−10¹³ m/s², so MOBIL's safety test always fails behind it: no NPC should ever cut in
ahead of it. With ``DiscreteMetaAction`` (LVLM2PID) the ego is an ``MDPVehicle`` and NPCs
do cut in. This module counts it, from highway-env's own state: a *cut-in* is an NPC whose
``lane_index`` changes into the ego's lane while it is ahead of the ego by at most
``ahead_m`` (30 m by default). Read per control step by an ``on_step`` hook; the
controller is untouched.

Run ``python -m benchmarks.cut_ins --workers 2`` (``--seeds``, ``--methods``,
``--ahead``, ``--condition ego_seen`` for the scenario in which the NPCs see the ego as a
follower with a target speed); it prints cut-ins per episode per method with a bootstrap
95 % interval.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from typing import Any


def count_cut_ins(
    before: Mapping[int, int],
    now: Mapping[int, tuple[int, float]],
    ego_lane: int,
    ahead_m: float = 30.0,
) -> int:
    """Cut-ins between two steps.

    Args:
      before: vehicle id -> lane index at the previous step.
      now: vehicle id -> (lane index, x - x_ego) at this step.
      ego_lane: the ego's lane at this step.
      ahead_m: how far ahead a cut-in counts [m].

    Returns:
      How many vehicles came from another lane into ``ego_lane`` and are ahead of the ego
      by at most ``ahead_m`` (vehicles new at this step do not count).
    """
    return sum(
        1
        for vid, (lane, dx) in now.items()
        if vid in before and before[vid] != lane == ego_lane and 0.0 < dx <= ahead_m
    )


class CutInCounter:
    """An ``on_step`` hook counting cut-ins in front of the ego (see the module doc)."""

    def __init__(self, ahead_m: float = 30.0):
        self.ahead_m = ahead_m
        self.count = 0
        self._lanes: dict[int, int] = {}

    def __call__(self, adapter: Any, obs: Any, report: Any, log: Any) -> None:
        env = adapter.unwrapped
        ego = env.vehicle
        x_ego = float(ego.position[0])
        now = {
            id(v): (int(v.lane_index[2]), float(v.position[0]) - x_ego)
            for v in env.road.vehicles
            if v is not ego
        }
        self.count += count_cut_ins(self._lanes, now, int(ego.lane_index[2]), self.ahead_m)
        self._lanes = {vid: lane for vid, (lane, _) in now.items()}


def count_episode(
    seed: int, method: str, ahead_m: float = 30.0, condition: str = "main"
) -> dict[str, Any]:
    """One episode of ``method`` under ``condition``; its cut-ins and outcome."""
    from benchmarks.experiment.conditions import CONDITIONS, episode_specs
    from benchmarks.experiment.factories import run_spec_episode

    (spec,) = episode_specs([CONDITIONS[condition]], [seed], (method,))
    counter = CutInCounter(ahead_m)
    log, _ = run_spec_episode(spec, on_step=counter)
    return {"seed": seed, "method": method, "cut_ins": counter.count, "crashed": log.crashed}


def main(argv: Sequence[str] | None = None) -> None:
    from benchmarks.experiment.seeds import SEEDS
    from benchmarks.experiment.stats import bootstrap_ci

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=list(SEEDS))
    ap.add_argument("--methods", nargs="*", default=["mpcbuilder", "direct", "pid"])
    ap.add_argument("--ahead", type=float, default=30.0, help="cut-in range ahead [m]")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument(
        "--condition",
        default="main",
        choices=["main", "ego_seen"],
        help="ego_seen: the NPCs see the ego as a follower with a target speed",
    )
    args = ap.parse_args(argv)
    jobs = [(s, m, args.ahead, args.condition) for m in args.methods for s in args.seeds]
    if args.workers > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(args.workers) as pool:
            rows = pool.starmap(count_episode, jobs)
    else:
        rows = [count_episode(*j) for j in jobs]
    print(f"cut-ins ahead of the ego (within {args.ahead:g} m), condition {args.condition}")
    print("| method | episodes | cut-ins | per episode, 95 % CI | episodes with any |")
    print("|---|---:|---:|---:|---:|")
    for m in args.methods:
        mine = [r["cut_ins"] for r in rows if r["method"] == m]
        est, lo, hi = bootstrap_ci(mine)
        print(
            f"| {m} | {len(mine)} | {sum(mine)} | {est:.2f} [{lo:.2f}, {hi:.2f}] | "
            f"{sum(1 for c in mine if c)} |"
        )


if __name__ == "__main__":
    main()
