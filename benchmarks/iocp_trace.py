"""Why a lane-change request the feasibility check refuses ends assisted or rejected.

Runs LVLM-MPCBuilder episodes (offline planner, the experiment's main condition) and
follows every lane-change request that was infeasible when it was made, step by step:
which constraint of the target OCP failed and by how much, the target lane's gap as the
LaneChange primitive sees it (the assigner's leader and follower, predicted at constant
speed), the same gap as the safe-lane-change metric measures it, the iOCP count, and how
the request ended. Each ended request is then classified (first match wins):

``assisted``
    the iOCP brought the target OCP to feasibility and the switch happened;
``superseded``
    the planner's next command replaced the target before ``n_max`` iOCP steps;
``other constraint``
    the last violation was not a LaneChange gap (e.g. the surrounding-vehicle region);
``gap not openable``
    no ego acceleration profile within the input bounds puts the ego inside the gap's
    window ``[x_rear + d, x_front - d]`` for a whole horizon starting within
    ``n_max`` control steps (the others at constant speed: :func:`openable`);
``held back by the own-lane leader``
    openable, but by no profile that keeps the origin lane's ACC safety distance (which
    the iOCP holds as ``O_prev``'s constraint) until the switch: the gap lies ahead of
    where the ego may go behind its own leader (:func:`openable` with ``leader``);
``check stricter than safety``
    at rejection the metric's gaps (body overlap, bumper gap >= 5 m) were safe;
``iOCP too weak``
    the gap was openable, the metric did not call it safe, and ``n_max`` steps of the iOCP
    did not open it.

Run ``python -m benchmarks.iocp_trace --out runs/iocp_trace`` (``--seeds``,
``--n-max``, ``--mppi-iterations``, ``--workers``); it writes ``requests.jsonl`` (one
record per request, with its per-step trace) and ``iocp_trace.md`` (the classification
table).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.iocp_report import compare, load, table


def openable(
    gap_x: np.ndarray,
    gap_v: np.ndarray,
    active: np.ndarray,
    v_ego: float,
    d_safe: float,
    t_max: float,
    horizon: float,
    a_bounds: tuple[float, float] = (-5.0, 5.0),
    v_bounds: tuple[float, float] = (0.0, 40.0),
    dt: float = 0.05,
    leader: Any = None,
) -> bool:
    """Whether some ego acceleration profile reaches the gap's window in time.

    As in the LaneChange primitive, each active slot constrains the longitudinal distance
    only, ``|x_ego(t) - (gap_x + gap_v t)| >= d_safe``, and the ego keeps its side of each
    slot: a slot ahead at the request (``gap_x >= 0``) must stay ``d_safe`` ahead, one
    behind ``d_safe`` behind. Profiles searched: a constant acceleration ``a`` in
    ``a_bounds`` (0.5 m/s² steps) for a duration ``s`` (0.25 s steps), then constant
    speed, the speed clipped to ``v_bounds``. Openable when, for some start
    ``tau <= t_max``, one profile keeps the ego in the window over ``[tau, tau + horizon]``.
    Positions are relative to the ego at the request (``x_ego(0) = 0``); the proxy is
    generous (no steering, no other constraint), so "not openable" is a strong statement.

    ``leader``: the origin lane's :class:`~mpcbuilder.primitives.AdaptiveCruise` (positions
    relative to the ego too), whose safety distance the iOCP keeps as ``O_prev``'s
    constraint until the switch: a profile then counts only while the ego is no closer to
    that leader's safety distance than at the request (``d_safe - gap`` no larger than
    ``max(0, d_safe - gap)`` now) from ``t = 0`` to the window's start. After the switch
    the ego is in the target lane, so the window itself is not held to it.
    """
    t = np.arange(0.0, t_max + horizon + 1e-9, dt)
    others = gap_x[None, :] + gap_v[None, :] * t[:, None]  # (T, n_gap)
    ahead = gap_x >= 0.0
    width = int(round(horizon / dt)) + 1
    starts = int(round(t_max / dt)) + 1
    if leader is not None:  # the leader's prediction does not depend on the profile
        lead_x, lead_v = (np.asarray(z, float) for z in leader.leader(t))
    for a in np.arange(a_bounds[0], a_bounds[1] + 1e-9, 0.5):
        for s in np.arange(0.0, t[-1] + 1e-9, 0.25):
            acc = np.where(t < s, a, 0.0)
            v = np.clip(v_ego + np.cumsum(acc) * dt, *v_bounds)
            x = np.concatenate([[0.0], np.cumsum(v[:-1]) * dt])
            rel = x[:, None] - others
            ok = np.where(ahead[None, :], -rel >= d_safe, rel >= d_safe) | ~active[None, :]
            good = ok.all(axis=1)
            # a window of `width` consecutive good samples starting at or before t_max
            run = np.convolve(good.astype(int), np.ones(width, int), mode="valid")
            can_start = run[:starts] == width
            if leader is not None:
                short = np.asarray(leader.safety_distance(v, lead_v), float) - (lead_x - x)
                held = np.cumsum(short > max(0.0, short[0]) + 1e-6) == 0  # prefix holds
                can_start &= held[:starts]
            if can_start.any():
                return True
    return False


@dataclasses.dataclass
class Request:
    """One infeasible lane-change request, followed until it ends."""

    seed: int
    step: int
    command: str
    origin: int
    target: int
    openable: bool | None = None
    openable_behind_leader: bool | None = None
    trace: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    outcome: str = ""
    cls: str = ""

    def record(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _lane_change_slots(builder: Any, task: Any, obs: Any) -> Any:
    from mpcbuilder.primitives import LaneChange

    lateral = builder.assigner.assign(task, obs).lateral
    return lateral if isinstance(lateral, LaneChange) else None


def _origin_leader(builder: Any, obs: Any) -> Any:
    """The ACC of the ego's lane (the origin lane at a request), positions relative to the
    ego (None: no leader)."""
    from mpcbuilder.primitives import AdaptiveCruise

    acc = builder.assigner.longitudinal(obs)  # the same for every task of this lane
    if not isinstance(acc, AdaptiveCruise):
        return None
    return dataclasses.replace(acc, x_lead=np.asarray(acc.x_lead) - obs.ego[0])


class Tracer:
    """Follows infeasible lane-change requests by wrapping ``builder.step``.

    The wrapper reads the builder's task and target *before* each step (what the step's
    feasibility check is about) and the step's report after it; the rest of the episode
    is untouched (instrumentation, not a different controller).
    """

    def __init__(self, builder: Any, seed: int, n_max: int, t_ctrl: float, horizon: float):
        self.builder, self.seed, self.n_max = builder, seed, n_max
        self.t_ctrl, self.horizon = t_ctrl, horizon
        self.requests: list[Request] = []
        self.open: Request | None = None
        self.k = 0
        inner = builder.step

        def step(obs: Any, command: Any = None) -> Any:
            task, asked = builder.task, builder.target
            u, report = inner(obs, command)
            self.observe(obs, task, asked, report)
            self.k += 1
            return u, report

        builder.step = step

    def observe(self, obs: Any, task: Any, asked: Any, report: Any) -> None:
        from mpcbuilder.driving.envs.gaps import lane_gaps

        switching = asked != task
        status = report.status.value
        if self.open is not None and (not switching or asked.lane != self.open.target):
            self._close(self.open, "superseded", obs)
        if self.open is None and switching and asked.is_lane_change and status != "feasible":
            self.open = Request(self.seed, self.k, asked.command.value, task.lane, asked.lane)
            slots = _lane_change_slots(self.builder, asked, obs)
            if slots is not None:
                gap = (
                    np.asarray(slots.gap_x) - obs.ego[0],
                    np.asarray(slots.gap_v),
                    np.asarray(slots.gap_active, bool),
                    float(obs.ego[3]),
                    float(slots.d_safe_lc),
                )
                reach = {"t_max": self.n_max * self.t_ctrl, "horizon": self.horizon}
                self.open.openable = openable(*gap, **reach)
                leader = _origin_leader(self.builder, obs)
                self.open.openable_behind_leader = (
                    self.open.openable
                    if leader is None or not self.open.openable
                    else openable(*gap, **reach, leader=leader)
                )
        if self.open is None:
            return
        v = report.violation
        g = lane_gaps(obs, self.open.target)
        own = lane_gaps(obs, obs.ego_lane)
        self.open.trace.append(
            {
                "k": self.k,
                "status": status,
                "iocp_steps": int(report.iocp_steps),
                "constraint": None if v is None else v.constraint,
                "amount": None if v is None else round(float(v.amount), 3),
                "front_gap": _finite(g.front_gap),
                "rear_gap": _finite(g.rear_gap),
                "v_ego": round(float(obs.ego[3]), 2),
                "own_front_gap": _finite(own.front_gap),
                "own_ttc": _finite(own.ttc_front),
            }
        )
        if status == "feasible":
            self._close(self.open, "assisted", obs)
        elif status == "rejected":
            self._close(self.open, "rejected", obs)

    def _close(self, req: Request, outcome: str, obs: Any) -> None:
        from mpcbuilder.driving.envs.gaps import lane_gaps

        req.outcome = outcome
        last = req.trace[-1] if req.trace else {}
        constraint = last.get("constraint") or ""
        if outcome in ("assisted", "superseded"):
            req.cls = outcome
        elif "gap[" not in constraint:
            req.cls = "other constraint"
        elif req.openable is False:
            req.cls = "gap not openable"
        elif req.openable_behind_leader is False:
            req.cls = "held back by the own-lane leader"
        elif lane_gaps(obs, req.target).is_safe():
            req.cls = "check stricter than safety"
        else:
            req.cls = "iOCP too weak"
        self.requests.append(req)
        self.open = None


def _finite(x: float) -> float | None:
    return None if not math.isfinite(x) else round(float(x), 2)


def trace_episode(
    seed: int,
    n_max: int = 100,
    max_steps: int | None = None,
    builder_options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run one main-condition LVLM-MPCBuilder episode and trace its infeasible requests.

    ``builder_options`` go to :func:`~mpcbuilder.driving.envs.highway_setup.highway_builder`
    (e.g. ``rho``, ``rho_growth``, ``include_target_cost``); the episode's metrics (those of
    the experiment's JSONL rows) come with the trace.
    """
    from benchmarks.experiment.conditions import CONDITIONS, episode_specs
    from benchmarks.experiment.factories import make_adapter, run_spec_episode
    from mpcbuilder.driving.envs.highway_setup import highway_builder
    from mpcbuilder.driving.envs.metrics import jsonable, summarize

    (spec,) = episode_specs([CONDITIONS["main"]], [seed], ("mpcbuilder",), max_steps=max_steps)
    options = dict(builder_options or {})
    builder = highway_builder(num_samples=spec.builder["num_samples"], n_max=n_max, **options)
    adapter = make_adapter(spec)
    composer = builder.composer
    tracer = Tracer(builder, seed, n_max, adapter.dt, composer.horizon * composer.dt)
    log, _ = run_spec_episode(spec, builder=builder, adapter=adapter)
    obs = adapter.observe(image=False)
    metrics = summarize(log, obs.lane_centers, adapter.n_steps)
    return {
        "seed": seed,
        "options": {"n_max": n_max, **options},
        "stats": log.builder_stats,
        "metrics": jsonable(metrics),
        "requests": [r.record() for r in tracer.requests],
    }


def main(argv: Sequence[str] | None = None) -> None:
    from benchmarks.experiment.seeds import SEEDS

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=list(SEEDS))
    ap.add_argument("--n-max", type=int, default=100, help="iOCP step limit (the paper: 50)")
    ap.add_argument("--max-steps", type=int, default=None)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--rho", type=float, nargs=2, default=None, metavar=("RHO_G", "RHO_H"))
    ap.add_argument(
        "--rho-growth", type=float, default=None, help="ρ multiplied by this per iOCP step"
    )
    ap.add_argument("--include-target-cost", action="store_true", help="add J_B (the prose's)")
    ap.add_argument("--iocp-margin", type=float, default=None, help="penalise g_B + margin")
    ap.add_argument("--iocp-guard", type=float, default=None, help="weight of O_prev's violations")
    ap.add_argument(
        "--mppi-iterations", type=int, default=None, help="MPPI updates per control step"
    )
    ap.add_argument(
        "--algorithm2",
        action="store_true",
        help="Algorithm 2 as written: no lesser-evil rule (the highway builder's default has it)",
    )
    ap.add_argument("--out", type=Path, default=Path("runs/iocp_trace"))
    ap.add_argument(
        "--compare", type=Path, nargs=2, metavar=("BASE", "OTHER"), help="compare two runs' folders"
    )
    args = ap.parse_args(argv)
    if args.compare:
        print(compare(load(args.compare[0]), load(args.compare[1])))
        return
    args.out.mkdir(parents=True, exist_ok=True)
    from tqdm import tqdm

    options: dict[str, Any] = {}
    if args.rho is not None:
        options["rho"] = tuple(args.rho)
    if args.rho_growth is not None:
        options["rho_growth"] = args.rho_growth
    if args.include_target_cost:
        options["include_target_cost"] = True
    if args.iocp_margin is not None:
        options["iocp_margin"] = args.iocp_margin
    if args.iocp_guard is not None:
        options["iocp_guard"] = args.iocp_guard
    if args.algorithm2:
        options["lesser_evil"] = False
    if args.mppi_iterations is not None:
        options["mppi_iterations"] = args.mppi_iterations
    jobs = [(s, args.n_max, args.max_steps, options) for s in args.seeds]
    if args.workers > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(args.workers) as pool:
            episodes = list(tqdm(pool.starmap(trace_episode, jobs), total=len(jobs)))
    else:
        episodes = [trace_episode(*j) for j in tqdm(jobs, desc="episodes")]
    with open(args.out / "requests.jsonl", "w") as f:
        for e in episodes:
            f.write(json.dumps(e) + "\n")
    md = table(episodes)
    (args.out / "iocp_trace.md").write_text(md)
    print(md)
    print(f"wrote {args.out / 'requests.jsonl'} and {args.out / 'iocp_trace.md'}")


if __name__ == "__main__":
    main()
