"""The command line of ``benchmarks/paper_table.py``: its flags, the conditions they ask
for, the planner they name and the episode time limit (``paper_table.py`` runs them)."""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmarks.experiment.conditions import (
    CONDITIONS,
    METHODS,
    Condition,
    literal_part_condition,
    sweep_condition,
)
from benchmarks.experiment.planner_choice import PLANNER_KINDS, PlannerChoice
from benchmarks.experiment.seeds import QUICK_SEEDS, RECKLESSNESS_SWEEP, SCALE_SEED_START

#: ``--quick``: control steps per episode and default workers.
QUICK_STEPS = 200
QUICK_WORKERS = 2

#: Default ``--episode-timeout`` per planner kind [s], for each phase of an attempt (the
#: worker's setup, the episode). Measured on the 2-core machine class: a 50 s offline
#: episode takes at most 25 s and a worker's first setup (full warm-up) 55 s; a local
#: model's episode up to 470 s.
EPISODE_TIMEOUT_S = {"offline": 600.0, "replay": 600.0, "openai": 3600.0, "local": 3600.0}


def parse_args(argv: list[str] | None = None, doc: str = "") -> argparse.Namespace:
    """The command line of ``benchmarks/paper_table.py`` (``doc``: its module docstring,
    the help's description and epilog)."""
    p = argparse.ArgumentParser(
        prog="paper_table.py",
        description=doc.split("\n\n")[0],
        epilog=doc.split("\n\n", 1)[1] if "\n\n" in doc else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    what = p.add_argument_group("what to run")
    what.add_argument(
        "--quick",
        action="store_true",
        help=f"CI size: seeds {list(QUICK_SEEDS)}, {QUICK_STEPS} steps, "
        f"{QUICK_WORKERS} workers (each overridable)",
    )
    what.add_argument(
        "--full",
        action="store_true",
        help="all of the paper's ablations: --no-safety-instruction --no-iocp --recklessness-sweep",
    )
    what.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        help="episode seeds (default: the 30 of benchmarks/experiment/seeds.py)",
    )
    what.add_argument(
        "--methods",
        nargs="+",
        default=list(METHODS),
        choices=METHODS,
        help="methods (default: all three)",
    )
    what.add_argument(
        "--no-safety-instruction",
        action="store_true",
        help="add Table III: the prompt without the safety instruction",
    )
    what.add_argument(
        "--no-iocp", action="store_true", help="add Fig. 7: LVLM-MPCBuilder with n_max = 0"
    )
    what.add_argument(
        "--recklessness-sweep",
        type=float,
        nargs="*",
        default=None,
        metavar="R",
        help=f"add the offline planner's recklessness sweep (default values "
        f"{list(RECKLESSNESS_SWEEP)})",
    )
    what.add_argument(
        "--literal",
        action="store_true",
        help="add Table I's literal costs (one indicator per primitive, Euclidean "
        "distance) for the two MPC methods",
    )
    what.add_argument(
        "--literal-parts",
        nargs="*",
        default=None,
        metavar="PART",
        help="add one condition per Table I form reverted alone, for LVLM-MPCBuilder "
        "(default: every part of mpcbuilder.driving.envs.highway_setup.LITERAL_PARTS)",
    )
    what.add_argument(
        "--ego-seen",
        action="store_true",
        help="add the scenario in which the NPCs see the ego as a follower with a target speed",
    )
    what.add_argument(
        "--algorithm2",
        action="store_true",
        help="add LVLM-MPCBuilder with Algorithm 2 as written (no lesser-evil rule)",
    )
    what.add_argument(
        "--no-self-iocp",
        action="store_true",
        help="add LVLM-MPCBuilder whose iOCP assists switches only: a task being executed "
        "that turned infeasible is solved as it is (beyond the paper)",
    )
    p.add_argument(
        "--self-iocp-keep-lane",
        action="store_true",
        help="add LVLM-MPCBuilder whose iOCP of a task with itself holds a kept lane only: "
        "a lane change being executed that turned infeasible is solved as it is",
    )
    what.add_argument(
        "--braking-leader",
        action="store_true",
        help="add the condition braking_leader: the ACC that allows for the leader braking "
        "at 4 m/s^2 and engages once that distance reaches the leader, the default since "
        "it was measured, so the same episodes as main (kept for the commands that chose "
        "it; Table I's ACC: --literal-parts braking_leader)",
    )
    what.add_argument(
        "--measured-braking",
        action="store_true",
        help="add both MPC methods with --braking-leader's ACC predicting its leader at "
        "the leader's measured braking (beyond the paper)",
    )
    what.add_argument(
        "--ess-floor",
        action="store_true",
        help="add both MPC methods with MPPI's effective-sample-size floor at 1%% of K "
        "(beyond the paper)",
    )
    what.add_argument(
        "--mppi-iterations", action="store_true", help="add both MPC methods with three MPPI "
        "updates per control step (beyond the paper)",
    )  # fmt: skip
    what.add_argument(
        "--mppi-iterations-ess", action="store_true", help="add both MPC methods with three "
        "MPPI updates per control step and --ess-floor's floor (beyond the paper)",
    )  # fmt: skip
    what.add_argument(
        "--braking-ess",
        action="store_true",
        help="add both MPC methods with --braking-leader and MPPI's effective-sample-size "
        "floor at 5%% of K (beyond the paper)",
    )
    what.add_argument(
        "--abort-solved",
        action="store_true",
        help="add LVLM-MPCBuilder with an abort test that solves for keeping the origin "
        "lane instead of checking it with the lane change's inputs (beyond the paper)",
    )
    what.add_argument(
        "--braking-abort",
        action="store_true",
        help="add LVLM-MPCBuilder with --braking-leader and --abort-solved together",
    )
    what.add_argument(
        "--target-lane-abort",
        action="store_true",
        help="add LVLM-MPCBuilder with --measured-braking and --abort-solved, aborting a "
        "lane change only for the target lane (beyond the paper)",
    )
    what.add_argument(
        "--iocp-margin",
        action="store_true",
        help="add LVLM-MPCBuilder with the iOCP margin alone (of the default's three "
        "departures from the paper's iOCP and keep-out region)",
    )
    what.add_argument(
        "--turned-bodies",
        action="store_true",
        help="add both MPC methods with turned bodies alone (of the default's three)",
    )
    what.add_argument(
        "--turned-margin",
        action="store_true",
        help="add LVLM-MPCBuilder with turned bodies and the iOCP margin, IDLE keeping the "
        "target lane (the default less IDLE continuing)",
    )
    what.add_argument(
        "--previous-default",
        action="store_true",
        help="add both MPC methods as the default was before turned bodies, the iOCP margin "
        "and IDLE continuing a lane change",
    )
    what.add_argument(
        "--idle-continues",
        action="store_true",
        help="add LVLM-MPCBuilder continuing a lane change in progress on IDLE, alone (of "
        "the default's three)",
    )
    what.add_argument(
        "--turned-margin-idle",
        action="store_true",
        help="add LVLM-MPCBuilder with --turned-margin and --idle-continues together (the "
        "default: the same episodes as main)",
    )
    what.add_argument(
        "--task-lane-leader",
        action="store_true",
        help="add both MPC methods with an ACC that follows the kept lane's leader when it "
        "is nearer than the ego lane's (beyond the paper)",
    )
    what.add_argument(
        "--feasibility-menu",
        action="store_true",
        help="add LVLM-MPCBuilder with MPC Builder's feasibility menu in view of the "
        "planner before each decision (beyond the paper)",
    )
    what.add_argument(
        "--steps", type=int, default=None, help="control steps per episode (default: 50 s = 1000)"
    )
    what.add_argument("--samples", type=int, default=1024, help="MPPI samples K (1024)")
    what.add_argument(
        "--trig",
        # mpcbuilder.trig.METHODS, written out: this module must not import JAX (a test
        # checks the two agree)
        choices=("xla", "polynomial"),
        default="xla",
        help="the MPC methods' bicycle sin/cos: XLA's (default) or the faster polynomial "
        "(KinematicBicycle.trig; part of the builder's key)",
    )

    plan = p.add_argument_group("planner")
    plan.add_argument("--planner", choices=PLANNER_KINDS, default="offline")
    plan.add_argument(
        "--model",
        default=None,
        help="model name (default: gpt-4o for openai and replay, smollm2 for local)",
    )
    plan.add_argument("--gguf", default=None, help="local: a .gguf file instead of the package's")
    plan.add_argument(
        "--llm-threads", type=int, default=None, help="local: server threads (default: its cores)"
    )
    plan.add_argument("--llm-ctx", type=int, default=4096, help="local: context size [tokens]")
    plan.add_argument("--base-url", default="https://api.openai.com/v1")
    plan.add_argument(
        "--api-key-env",
        default="OPENAI_API_KEY",
        help="name of the environment variable holding the API key",
    )
    plan.add_argument("--no-vision", action="store_true", help="text-only prompts")
    plan.add_argument(
        "--record",
        default=None,
        metavar="DIR",
        help="openai, local: record each episode's exchanges to DIR/<episode>.jsonl",
    )
    plan.add_argument(
        "--recording",
        default=None,
        metavar="DIR",
        help="replay: the --record folder of an earlier run",
    )

    run = p.add_argument_group("how to run")
    run.add_argument(
        "--engine",
        choices=("highway-env", "jax"),
        default="highway-env",
        help="jax: the MPC methods' episodes as batched in-graph programs "
        "(mpcbuilder.driving.closed_loop; LVLM2PID stays on highway-env)",
    )
    run.add_argument(
        "--episodes",
        type=int,
        default=None,
        metavar="N",
        help=f"N episodes on the seeds {SCALE_SEED_START} .. {SCALE_SEED_START} + N - 1 "
        "(instead of --seeds)",
    )
    run.add_argument(
        "--batch",
        type=int,
        default=32,
        help="--engine jax: episodes per compiled program (32)",
    )
    run.add_argument(
        "--out",
        default=None,
        help="output folder (default runs/paper_table, runs/paper_table_quick)",
    )
    run.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes (default: the machine's cores; --quick: 2)",
    )
    run.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="run the episodes as Ray tasks: 'auto', an address, or 'local'",
    )
    cache = run.add_mutually_exclusive_group()
    cache.add_argument(
        "--compile-cache",
        "--jax-cache",
        dest="jax_cache",
        default=None,
        metavar="DIR",
        help="JAX's persistent compilation cache, shared by the workers and kept for the "
        "next run (default: $MPCBUILDER_COMPILE_CACHE, else $XDG_CACHE_HOME/mpcbuilder/jax, "
        "else ~/.cache/mpcbuilder/jax; 'none' is --no-compile-cache)",
    )
    cache.add_argument(
        "--no-compile-cache",
        action="store_true",
        help="no persistent compilation cache: every worker compiles afresh",
    )
    run.add_argument(
        "--minimal-warmup",
        action="store_true",
        help="compile only the steady-state MPC structure up front (default with --quick)",
    )
    run.add_argument(
        "--no-pin",
        action="store_true",
        help="do not pin each worker to one core (XLA then threads each worker's kernels)",
    )
    run.add_argument(
        "--episode-timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help="per-episode limit: a worker whose setup or episode runs longer is killed and "
        "replaced, the episode tried once more, then recorded as failed (default: "
        + ", ".join(f"{k} {v:g} s" for k, v in EPISODE_TIMEOUT_S.items())
        + ": several times the longest episode measured; 0: no limit)",
    )
    run.add_argument(
        "--retry-failed",
        action="store_true",
        help="run again the episodes the JSONL records as failed (a resume keeps them failed)",
    )
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument(
        "--log-level", default="warning", choices=("debug", "info", "warning", "error")
    )
    run.add_argument(
        "--report-only", action="store_true", help="only rebuild the report from the JSONL"
    )
    run.add_argument(
        "--compare",
        nargs="+",
        default=(),
        metavar="DIR",
        help="show the main condition of these earlier runs (their episodes.jsonl) on the "
        "same seeds next to this run's, e.g. the offline emulation's",
    )
    args = p.parse_args(argv)
    if args.full:
        args.no_safety_instruction = args.no_iocp = True
        if args.recklessness_sweep is None:
            args.recklessness_sweep = []
    if args.recklessness_sweep is not None and not args.recklessness_sweep:
        args.recklessness_sweep = list(RECKLESSNESS_SWEEP)
    if args.recklessness_sweep and args.planner != "offline":
        p.error("--recklessness-sweep needs the offline planner")
    if args.episodes is not None:
        if args.seeds is not None:
            p.error("--episodes and --seeds: give one of them")
        if args.episodes < 1:
            p.error("--episodes must be >= 1")
        args.seeds = list(range(SCALE_SEED_START, SCALE_SEED_START + args.episodes))
    if args.batch < 1:
        p.error("--batch must be >= 1")
    if args.engine == "jax" and args.planner != "offline":
        p.error("--engine jax runs the offline planner (its in-graph twin)")
    if args.engine == "jax" and args.feasibility_menu:
        p.error("--engine jax has no feasibility menu")
    if args.planner == "replay" and not args.recording:
        p.error("--planner replay needs --recording DIR")
    if args.model is None:
        args.model = "smollm2" if args.planner == "local" else "gpt-4o"
    if args.planner == "local":
        args.no_vision = True  # no packaged model sees images
    for r in args.recklessness_sweep or ():
        if not 0.0 <= r <= 1.0:
            p.error(f"recklessness {r} is not in [0, 1]")
    return args


#: The flags that add conditions, in report order: (the flag's dest, the named condition
#: it adds; None: ``--literal-parts``, one condition per part).
_FLAG_DESTS = (
    "no_safety_instruction", "no_iocp", "literal", "literal_parts", "ego_seen", "algorithm2",
    "no_self_iocp", "self_iocp_keep_lane", "feasibility_menu", "braking_leader",
    "measured_braking", "ess_floor", "mppi_iterations", "mppi_iterations_ess", "braking_ess",
    "abort_solved", "braking_abort", "target_lane_abort", "previous_default", "iocp_margin",
    "turned_bodies", "turned_margin", "idle_continues", "turned_margin_idle", "task_lane_leader",
)  # fmt: skip
_RENAMED = {"no_safety_instruction": "no_safety", "literal_parts": None, "feasibility_menu": "menu"}
CONDITION_FLAGS: tuple[tuple[str, str | None], ...] = tuple(
    (dest, _RENAMED.get(dest, dest)) for dest in _FLAG_DESTS
)


def conditions_for(args: argparse.Namespace) -> list[Condition]:
    """The conditions the flags ask for, in report order (the main one always first)."""
    out = [CONDITIONS["main"]]
    for dest, name in CONDITION_FLAGS:
        if name is None and args.literal_parts is not None:
            from mpcbuilder.driving.envs.highway_setup import LITERAL_PARTS

            out += [literal_part_condition(p) for p in args.literal_parts or LITERAL_PARTS]
        elif name is not None and getattr(args, dest):
            out.append(CONDITIONS[name])
    for r in sorted(set(args.recklessness_sweep or ())):
        out.append(sweep_condition(r))
    return out


def planner_choice(args: argparse.Namespace) -> PlannerChoice:
    return PlannerChoice(
        kind=args.planner,
        model=args.model,
        base_url=args.base_url,
        api_key_env=args.api_key_env,
        vision=not args.no_vision,
        record_dir=str(Path(args.record).resolve()) if args.record else None,
        recording_dir=str(Path(args.recording).resolve()) if args.recording else None,
        gguf=str(Path(args.gguf).resolve()) if args.gguf else None,
        llm_threads=args.llm_threads,
        llm_ctx=args.llm_ctx,
    )


def episode_timeout(args: argparse.Namespace) -> float | None:
    """``--episode-timeout`` in seconds (None: no limit), by default the planner kind's."""
    if args.episode_timeout is None:
        return EPISODE_TIMEOUT_S[args.planner]
    return args.episode_timeout if args.episode_timeout > 0 else None
