"""One highway-env episode of the experiment, traced step by step: what the controller's
ACC saw of its leader, and the safety distance it held (the question behind a rear-end
collision).

    python -m benchmarks.episode_trace --seed 1085
    python -m benchmarks.episode_trace --seed 1085 --condition braking_leader

Runs the episode exactly as ``benchmarks/paper_table.py`` does (the same spec, scenario,
builder and offline planner; ``--condition`` names one of its conditions) and writes into
``--out``:

- ``trace_<seed>_<condition>.csv``: per control step, the state *after* the step (time,
  ego x, y, heading, speed, lane), the input applied, the switcher's status, the task,
  the iOCP count, MPPI's effective sample size (1: the weight on one sample, whose noise
  is the input applied), the violated constraint, the lesser-evil abort test on the steps
  that ran it (taken or declined, and the excess of the lane change and of keeping the
  origin lane it compared), the ACC's leader as the assigner gave
  it (centre-to-centre gap, speed) with the safety distance ``d_safe(v)`` for a leader at
  constant speed and for one braking at ``--leader-decel``, and the clearance between the
  ego's body and the nearest car's with the TTC of a car in its path
  (:mod:`mpcbuilder.driving.envs.clearance`);
- ``trace_<seed>_<condition>.png``: speeds, gap against both safety distances, the
  acceleration and MPPI's ESS, with the switcher's iOCP steps shaded;
- with ``--gif SECONDS``, ``trace_<seed>_<condition>.gif``: highway-env's view of the
  episode's last SECONDS (the whole episode if shorter), with MPPI's predicted path
  coloured by the switcher's state and its task, at real time.

    python -m benchmarks.episode_trace --seed 1845 --steps 120 --gif 6
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

COLUMNS = (
    "step",
    "t",
    "x",
    "y",
    "theta",
    "v",
    "lane",
    "a",
    "delta",
    "status",
    "task",
    "target",
    "n_iocp",
    "ess",
    "violation",
    "abort",
    "abort_lc_excess",
    "abort_keep_excess",
    "abort_lateral_ok",
    "lead_gap",
    "lead_v",
    "d_safe_constant",
    "d_safe_braking",
    "clearance",
    "ttc_path",
)


def _abort_columns(check: Any) -> dict[str, Any]:
    """The abort test's verdict, its two excesses and whether the lane change passed
    without its longitudinal constraints; blank and NaN on steps without one."""
    if check is None:
        return {
            "abort": "",
            "abort_lc_excess": np.nan,
            "abort_keep_excess": np.nan,
            "abort_lateral_ok": "",
        }
    return {
        "abort": "taken" if check.aborted else "declined",
        "abort_lc_excess": check.lane_change_excess,
        "abort_keep_excess": check.keep_excess,
        "abort_lateral_ok": "" if check.lateral_feasible is None else check.lateral_feasible,
    }


class LeaderTrace:
    """An ``on_step`` hook that records the ACC's leader and both safety distances."""

    def __init__(self, builder: Any, leader_decel: float):
        acc = builder.assigner.adaptive_cruise
        self.assigner = builder.assigner
        # The two ACCs differ only in the leader's braking: d_safe is the primitive's own.
        self.constant = dataclasses.replace(acc, leader_decel=0.0)
        self.braking = dataclasses.replace(acc, leader_decel=leader_decel)
        self.rows: list[dict[str, Any]] = []

    def __call__(self, adapter: Any, obs: Any, report: Any, log: Any) -> None:
        from mpcbuilder.driving.envs.clearance import body_clearance

        k = len(log.u) - 1
        lon = self.assigner.longitudinal(obs, report.task)
        has_leader = hasattr(lon, "x_lead")
        ego = obs.ego
        row = {
            "step": k,
            "t": obs.time,
            "x": ego[0],
            "y": ego[1],
            "theta": ego[2],
            "v": ego[3],
            "lane": obs.ego_lane,
            "a": log.u[k][0],
            "delta": log.u[k][1],
            "status": report.status.name,
            "task": f"{report.task.command.value}:{report.task.lane}",
            "target": f"{report.target.command.value}:{report.target.lane}",
            "n_iocp": report.iocp_steps,
            "ess": report.ess,
            "violation": "" if report.violation is None else report.violation.constraint,
            **_abort_columns(report.abort_check),
            "lead_gap": float(lon.x_lead) - ego[0] if has_leader else np.nan,
            "lead_v": float(lon.v_lead) if has_leader else np.nan,
            "d_safe_constant": np.nan,
            "d_safe_braking": np.nan,
            **dict(zip(("clearance", "ttc_path"), body_clearance(obs), strict=True)),
        }
        if has_leader:
            for name, acc in (("constant", self.constant), ("braking", self.braking)):
                row[f"d_safe_{name}"] = float(acc.safety_distance(ego[3], lon.v_lead))
        self.rows.append(row)


def trace_episode(
    seed: int,
    condition: str = "main",
    method: str = "mpcbuilder",
    steps: int | None = None,
    leader_decel: float = 4.0,
    min_ess: float | None = None,
    frames: Any = None,
) -> tuple[list[dict[str, Any]], Any]:
    """Run one episode of the experiment with the trace hook: ``(rows, EpisodeLog)``.

    ``min_ess`` replaces the condition's MPPI effective-sample-size floor (a fraction of
    K) when given: the same episode with the weights kept from collapsing. ``frames``, a
    :class:`~mpcbuilder.driving.envs.render.FrameRecorder`, renders the episode too
    (rendering reads the simulator's state and does not change it).
    """
    from benchmarks.experiment.conditions import CONDITIONS, episode_specs
    from benchmarks.experiment.factories import make_adapter, make_builder, make_planner
    from mpcbuilder.driving.envs.episode import LoopConfig, run_episode

    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; choose from {sorted(CONDITIONS)}")
    if method == "pid":
        raise ValueError("the trace reads the MPC builder's ACC: method mpcbuilder or direct")
    cond = CONDITIONS[condition]
    if min_ess is not None:  # MPPIParams refuses a value outside [0, 1]
        cond = dataclasses.replace(cond, min_ess=min_ess)
    (spec,) = episode_specs([cond], [seed], methods=(method,), max_steps=steps)
    adapter, builder = make_adapter(spec), make_builder(spec)
    if frames is not None and not adapter.config.render:
        from mpcbuilder.driving.envs.highway import HighwayAdapter

        adapter.close()
        adapter = HighwayAdapter(dataclasses.replace(adapter.config, render=True))
    hook = LeaderTrace(builder, leader_decel)

    def on_step(*args: Any) -> None:
        hook(*args)
        if frames is not None:
            frames(*args)

    log = run_episode(
        adapter,
        make_planner(spec),
        builder,
        LoopConfig(method=method, max_steps=steps),
        seed=seed,
        on_step=on_step,
    )
    adapter.close()
    return hook.rows, log


def write_csv(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: f"{v:.4f}" if isinstance(v, float) else v for k, v in r.items()})
    return path


def plot_trace(rows: Sequence[dict[str, Any]], path: Path, title: str, leader_decel: float) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    col = {k: np.array([r[k] for r in rows]) for k in COLUMNS}
    t = col["t"].astype(float)
    fig, (ax_v, ax_g, ax_a, ax_e) = plt.subplots(4, 1, figsize=(10, 9), sharex=True)
    ax_v.plot(t, col["v"], color="tab:green", label="ego")
    ax_v.plot(t, col["lead_v"], color="tab:purple", label="ACC's leader")
    ax_v.set_ylabel("speed [m/s]")
    ax_g.plot(t, col["lead_gap"], color="k", label="gap to the leader (centre to centre)")
    ax_g.plot(
        t, col["d_safe_constant"], color="tab:orange", label="d_safe, leader at constant speed"
    )
    ax_g.plot(
        t,
        col["d_safe_braking"],
        color="tab:red",
        ls="--",
        label=f"d_safe, leader braking at {leader_decel:g} m/s²",
    )
    ax_g.set_ylabel("[m]")
    ax_a.plot(t, col["a"], color="tab:blue")
    ax_a.set_ylabel("acceleration [m/s²]")
    # ESS 1: the input applied is one sample's noise (NaN for a solver without weights)
    ax_e.semilogy(t, col["ess"].astype(float), color="tab:gray")
    ax_e.set_ylabel("MPPI's ESS")
    ax_e.set_xlabel("time [s]   (shaded: iOCP steps)")
    iocp = col["status"] == "ASSISTED"
    for ax in (ax_v, ax_g, ax_a, ax_e):
        band = ax.get_xaxis_transform()
        ax.fill_between(t, 0, 1, where=iocp, color="orange", alpha=0.15, transform=band)
    for ax in (ax_v, ax_g):
        ax.legend(loc="upper right", fontsize=7)
    ax_v.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--condition", default="main", help="an experiment condition (default main)")
    p.add_argument("--method", default="mpcbuilder", choices=("mpcbuilder", "direct"))
    p.add_argument("--steps", type=int, default=None, help="control steps (default: 1000)")
    p.add_argument(
        "--leader-decel",
        type=float,
        default=4.0,
        help="the leader braking of the second safety distance shown [m/s^2] (default 4)",
    )
    p.add_argument(
        "--min-ess",
        type=float,
        default=None,
        help="MPPI's ESS floor as a fraction of K, replacing the condition's (default: its own)",
    )
    p.add_argument(
        "--gif",
        type=float,
        default=None,
        metavar="SECONDS",
        help="also write highway-env's view of the episode's last SECONDS as a GIF",
    )
    p.add_argument(
        "--frame-every", type=int, default=2, help="--gif: render every n-th control step (2)"
    )
    p.add_argument("--out", type=Path, default=Path("runs/trace"))
    args = p.parse_args(argv)
    if args.gif is not None and args.gif <= 0:
        p.error("--gif must be > 0 seconds")
    if args.frame_every < 1:
        p.error("--frame-every must be >= 1")
    if args.leader_decel < 0:
        p.error("--leader-decel must be >= 0")
    if args.min_ess is not None and not 0.0 <= args.min_ess <= 1.0:
        p.error("--min-ess must be in [0, 1]")
    args.out.mkdir(parents=True, exist_ok=True)
    frames = None
    if args.gif is not None:
        from mpcbuilder.driving.envs.render import FrameRecorder

        frames = FrameRecorder(every=args.frame_every, last_seconds=args.gif)
    rows, log = trace_episode(
        args.seed, args.condition, args.method, args.steps, args.leader_decel, args.min_ess, frames
    )
    end = "collision" if log.crashed else "off-road" if log.offroad else "no collision"
    floor = "" if args.min_ess is None else f"_ess{args.min_ess:g}"
    stem = f"trace_{args.seed}_{args.condition}{floor}"
    floor_text = "" if args.min_ess is None else f", ESS >= {args.min_ess:g} K"
    title = (
        f"seed {args.seed}, {args.condition}{floor_text}, {args.method}: "
        f"{end} after {len(rows)} steps"
    )
    print(title)
    print(f"  {write_csv(rows, args.out / f'{stem}.csv')}")
    print(f"  {plot_trace(rows, args.out / f'{stem}.png', title, args.leader_decel)}")
    if frames is not None:
        print(f"  {frames.write(args.out / f'{stem}.gif')}")


if __name__ == "__main__":
    main()
