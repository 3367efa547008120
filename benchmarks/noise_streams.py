"""One highway-env scene driven with several MPPI noise streams, per builder setting.

    python -m benchmarks.noise_streams --seed 3 --steps 150 --streams 5
    python -m benchmarks.noise_streams --seed 105 --planner offline --setting default
    python -m benchmarks.noise_streams --seed 118 --steps 60 --planner offline --method direct

Where no sample of MPPI is feasible (an iOCP boxed in behind a leader braking hard), the
way out is MPPI's draw, and one noise stream says little about a setting. This drives the
same scene (highway-env's seed) with the noise keys ``seed + 1000 n`` for ``n`` in
``0 .. streams - 1`` (stream 0 is the experiment's and the tests' key,
``LoopConfig.noise_key``) and prints, per setting and stream, whether the ego collided and
at which step, its closest approach to its own lane's leader and the closest clearance
between bodies (:func:`~mpcbuilder.driving.envs.metrics.summarize`).

Settings (``--setting``, any of): ``default`` (the highway builder's), ``previous`` (before
turned bodies, the iOCP margin and IDLE continuing a lane change), ``turned`` (turned
bodies without the margin), ``margin`` (the margin without turned bodies), ``ess`` (the
default with MPPI's effective-sample-size floor at 1 % of K, ``MPPI(min_ess=0.01)``: where
no sample is feasible, the weights otherwise sit on one sample, whose noise is then the
input applied), ``no_self`` (the default without the iOCP of a task with itself,
``self_iocp=False``: a task being executed that turned infeasible is solved as it is),
``keep_lane_self`` (``self_iocp="keep_lane"``: so is a lane change, a kept lane is not),
``iterations`` (three MPPI updates per control step, ``mppi_iterations=3``) and
``iterations_ess`` (three updates with the ESS floor: where every update's weights sit on
one sample, each adds that sample's noise to the input).
The planner is ``idle`` (IDLE at every plan: the ego must stay in its
lane) or ``offline`` (the experiment's, at the safety instruction's recklessness). The
method is LVLM-MPCBuilder (``mpcbuilder``, the default) or LVLM2MPC (``direct``: the
setting's builder without the switcher), so the two can be compared stream by stream.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from benchmarks.experiment.conditions import PREVIOUS_OPTIONS

#: The builder options of each setting (``highway_builder``'s keywords).
SETTINGS: dict[str, dict[str, Any]] = {
    "default": {},
    "previous": PREVIOUS_OPTIONS,
    "turned": {"iocp_margin": 0.0},
    "margin": {"turned_bodies": False},
    "ess": {"min_ess": 0.01},
    "no_self": {"self_iocp": False},
    "keep_lane_self": {"self_iocp": "keep_lane"},
    "iterations": {"mppi_iterations": 3},
    "iterations_ess": {"mppi_iterations": 3, "min_ess": 0.01},
}
#: The MPC methods: the switcher (LVLM-MPCBuilder) or the direct solve (LVLM2MPC).
METHODS = ("mpcbuilder", "direct")
#: How far apart the streams' keys are (stream n of seed s: ``s + KEY_STRIDE * n``).
KEY_STRIDE = 1000


def make_builder(setting: str, method: str, num_samples: int) -> Any:
    """The highway builder of ``setting`` for ``method`` (``direct``: no switcher)."""
    from mpcbuilder.driving.envs.highway_setup import highway_builder

    switcher = method == "mpcbuilder"
    return highway_builder(num_samples=num_samples, use_switcher=switcher, **SETTINGS[setting])


def drive(
    seed: int,
    setting: str,
    stream: int,
    steps: int,
    planner: str,
    num_samples: int,
    builder: Any = None,
    method: str = "mpcbuilder",
) -> dict[str, Any]:
    """One episode of ``setting`` on ``seed``'s scene with noise stream ``stream``;
    ``builder``: that setting's for ``method``, to reuse its compiled steps (None: a new
    one)."""
    from mpcbuilder.driving import Command
    from mpcbuilder.driving.envs import HighwayAdapter, HighwayConfig
    from mpcbuilder.driving.envs.episode import LoopConfig, run_episode
    from mpcbuilder.driving.envs.metrics import summarize
    from planner.base import FixedPlanner
    from planner.hurried import HurriedDriverPlanner

    if setting not in SETTINGS:
        raise ValueError(f"setting must be one of {tuple(SETTINGS)}, got {setting!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if builder is None:
        builder = make_builder(setting, method, num_samples)
    plan = FixedPlanner(Command.IDLE) if planner == "idle" else HurriedDriverPlanner(True)
    adapter = HighwayAdapter(HighwayConfig())
    try:
        cfg = LoopConfig(method=method, max_steps=steps, noise_key=seed + KEY_STRIDE * stream)
        log = run_episode(adapter, plan, builder, cfg, seed=seed)
        lanes = adapter.observe(image=False).lane_centers
    finally:
        adapter.close()
    m = summarize(log, lanes, steps)
    return {
        "method": method,
        "setting": setting,
        "stream": stream,
        "steps": m["steps"],
        "collision": m["collision"],
        "min_front_gap_m": m["min_front_gap_m"],
        "min_clearance_m": m["min_clearance_m"],
    }


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=int, default=3, help="highway-env's scene (default 3)")
    p.add_argument("--steps", type=int, default=150, help="control steps (default 150)")
    p.add_argument("--streams", type=int, default=5, help="noise streams (default 5)")
    p.add_argument(
        "--setting", nargs="+", default=list(SETTINGS), choices=list(SETTINGS), metavar="S"
    )
    p.add_argument("--planner", default="idle", choices=("idle", "offline"))
    p.add_argument("--method", default="mpcbuilder", choices=METHODS)
    p.add_argument("--num-samples", type=int, default=1024, help="MPPI's K (default 1024)")
    args = p.parse_args(argv)
    if args.streams < 1 or args.steps < 1:
        p.error("--streams and --steps must be at least 1")
    rows = []
    for setting in args.setting:
        # one builder per setting: the episode's reset re-keys it, and its steps compile once
        builder = make_builder(setting, args.method, args.num_samples)
        for n in range(args.streams):
            r = drive(
                args.seed, setting, n, args.steps, args.planner, args.num_samples, builder,
                args.method,
            )  # fmt: skip
            rows.append(r)
            end = f"collided at step {r['steps']}" if r["collision"] else "no collision"
            print(
                f"{setting:>8} stream {n}: {end:<22} leader {r['min_front_gap_m']:6.2f} m"
                f"  clearance {r['min_clearance_m']:6.3f} m",
                flush=True,
            )
        hits = sum(r["collision"] for r in rows if r["setting"] == setting)
        print(f"{setting:>8}: {hits} of {args.streams} streams collide", flush=True)
    return rows


if __name__ == "__main__":
    main()
