"""The paper's experiment (Section V: Tables II, III, Fig. 7) as one command.

Runs LVLM-MPCBuilder, LVLM2MPC and LVLM2PID on the 30 seeds of
:mod:`benchmarks.experiment.seeds` with the paper's settings, in parallel over the
machine's cores (or on a Ray cluster), and writes into ``--out``:

- ``episodes.jsonl``: one line per episode (seed, method, condition, every metric);
  an interrupted run started again resumes from it, a finished one does nothing; an
  episode whose worker died or that ran past ``--episode-timeout``, twice, is a failure
  record there (with its reason), counted in the report and kept by a resume;
- ``report.md``: Table II and Table III laid out like the paper's, ours next to the
  paper's reference values, the iOCP ablation (Fig. 7), the recklessness sweep, all
  metrics with confidence intervals, per-episode rows, definitions;
- plots: ``safety_by_method.png``, ``fig7_travel_distance.png``,
  ``recklessness_sweep.png``.

Examples::

    python benchmarks/paper_table.py                    # Table II: 3 methods x 30 seeds
    python benchmarks/paper_table.py --full             # + Table III, Fig. 7, the sweep
    python benchmarks/paper_table.py --quick            # CI: 2 seeds x 200 steps
    python benchmarks/paper_table.py --no-iocp --seeds 100 101 --workers 2
    python benchmarks/paper_table.py --full --ray auto  # the same episodes on a Ray cluster
    python benchmarks/paper_table.py --report-only --out runs/paper_table
    python benchmarks/paper_table.py --planner local --out runs/paper_table_local

Ablation flags add conditions to the main one (Table III and Fig. 7 are differences from
it). The offline planner (default) needs no network; ``--planner openai`` sends the same
prompt and BEV image to an OpenAI-compatible endpoint (``--record DIR`` keeps the
exchanges), ``--planner replay --recording DIR`` replays them, and ``--planner local``
runs a packaged language model on a local llama.cpp server, text only, on the seeds of
``LOCAL_LLM_SEEDS`` by default (one episode at a time, the server on the other cores).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    # Run as a script (python benchmarks/paper_table.py): make the repository importable.
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.experiment.conditions import (  # noqa: E402
    CONDITIONS,
    METHODS,
    PLANNER_KINDS,
    Condition,
    PlannerChoice,
    episode_specs,
    literal_part_condition,
    sweep_condition,
)
from benchmarks.experiment.runner import (  # noqa: E402
    RunSettings,
    code_fingerprint,
    load_records,
    run_experiment,
)
from benchmarks.experiment.seeds import (  # noqa: E402
    LOCAL_LLM_SEEDS,
    QUICK_SEEDS,
    RECKLESSNESS_SWEEP,
    SEEDS,
)
from benchmarks.experiment.summary import (  # noqa: E402
    comparisons,
    planner_description,
    print_headline,
)

#: ``--quick``: control steps per episode and default workers.
QUICK_STEPS = 200
QUICK_WORKERS = 2

#: Default ``--episode-timeout`` per planner kind [s], for each phase of an attempt (the
#: worker's setup, the episode). Measured on the 2-core machine class: a 50 s offline
#: episode takes at most 25 s and a worker's first setup (full warm-up) 55 s; a local
#: model's episode up to 470 s.
EPISODE_TIMEOUT_S = {"offline": 600.0, "replay": 600.0, "openai": 3600.0, "local": 3600.0}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(
        prog="paper_table.py",
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 1)[1],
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
        "(default: all five: indicator shaping closing_speed time_gap euclidean)",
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
        "--feasibility-menu",
        action="store_true",
        help="add LVLM-MPCBuilder with MPC Builder's feasibility menu in view of the "
        "planner before each decision (beyond the paper)",
    )
    what.add_argument(
        "--steps", type=int, default=None, help="control steps per episode (default: 50 s = 1000)"
    )
    what.add_argument("--samples", type=int, default=1024, help="MPPI samples K (1024)")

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


def conditions_for(args: argparse.Namespace) -> list[Condition]:
    """The conditions the flags ask for, in report order (the main one always first)."""
    out = [CONDITIONS["main"]]
    if args.no_safety_instruction:
        out.append(CONDITIONS["no_safety"])
    if args.no_iocp:
        out.append(CONDITIONS["no_iocp"])
    if args.literal:
        out.append(CONDITIONS["literal"])
    if args.literal_parts is not None:
        from mpcbuilder.driving.envs.highway_setup import LITERAL_PARTS

        out += [literal_part_condition(p) for p in args.literal_parts or LITERAL_PARTS]
    if args.ego_seen:
        out.append(CONDITIONS["ego_seen"])
    if args.algorithm2:
        out.append(CONDITIONS["algorithm2"])
    if args.feasibility_menu:
        out.append(CONDITIONS["menu"])
    for r in sorted(set(args.recklessness_sweep or ())):
        out.append(sweep_condition(r))
    return out


def _planner_choice(args: argparse.Namespace) -> PlannerChoice:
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


def main(argv: list[str] | None = None) -> int:
    """Run (or resume) the experiment and write the report.

    Returns:
      The exit status: 0, or 1 when a requested episode is recorded as failed (its
      worker died or it timed out every attempt, or it raised; ``--retry-failed`` runs it
      again).
    """
    from benchmarks.experiment.report import write_report

    args = parse_args(argv)
    from mpcbuilder.driving.envs.console import configure_logging

    configure_logging(args.log_level)
    default_seeds = LOCAL_LLM_SEEDS if args.planner == "local" else SEEDS
    seeds = args.seeds if args.seeds is not None else (QUICK_SEEDS if args.quick else default_seeds)
    steps = args.steps if args.steps is not None else (QUICK_STEPS if args.quick else None)
    workers = args.workers if args.workers is not None else (QUICK_WORKERS if args.quick else None)
    if args.planner == "local" and workers is None:
        workers = 1  # one episode at a time: the model server takes the other cores
    out = Path(args.out or ("runs/paper_table_quick" if args.quick else "runs/paper_table"))
    out.mkdir(parents=True, exist_ok=True)
    jsonl = out / "episodes.jsonl"
    conditions = conditions_for(args)
    choice = _planner_choice(args)
    specs = episode_specs(conditions, seeds, args.methods, steps, choice, args.samples)

    t0 = time.perf_counter()
    if args.report_only:
        records = load_records(jsonl)
        rows = {s.key: records.rows[s.key] for s in specs if s.key in records.rows}
        failures = {s.key: records.failures[s.key] for s in specs if s.key in records.failures}
    else:
        cache = None
        if not (args.no_compile_cache or args.jax_cache == "none"):
            from mpcbuilder.runtime import enable_persistent_cache

            # Resolves the folder and checks it is writable (warns and returns None if not).
            cache = enable_persistent_cache(args.jax_cache)
        print(f"compile cache: {cache or 'off'}", file=sys.stderr)
        settings = RunSettings(
            jax_cache_dir=cache,
            code=code_fingerprint(),
            # A few 200-step episodes do not meet most structures: compile those lazily.
            warmup="minimal" if args.quick or args.minimal_warmup else "full",
            pin_cores=not args.no_pin,
            episode_timeout_s=_episode_timeout(args),
        )
        n_unique = len({s.key for s in specs})
        print(
            f"{n_unique} episodes ({len(specs)} requested across {len(conditions)} "
            f"conditions) -> {jsonl}",
            file=sys.stderr,
        )
        result = run_experiment(
            specs,
            jsonl,
            workers=workers,
            ray_address=args.ray,
            settings=settings,
            progress=not args.no_progress,
            retry_failed=args.retry_failed,
        )
        rows, failures, failed = result.rows, result.failures, len(result.failed)
        print(
            f"ran {result.ran} episodes ({n_unique - result.ran - failed} found in the JSONL"
            f"{f', {failed} FAILED' if failed else ''}) on {result.workers} "
            f"{result.backend} workers in {result.wall_s:.1f} s"
            f"{f'; {result.retried} attempts retried' if result.retried else ''}",
            file=sys.stderr,
        )
        if len(failures) > failed:
            print(
                f"{len(failures) - failed} episodes are recorded as failed by an earlier run "
                "and stay so (--retry-failed runs them again)",
                file=sys.stderr,
            )
        if result.stale:
            print(
                f"warning: {result.stale} of the episodes found in {jsonl} come from other "
                f"code than this checkout's (fingerprint {settings.code}); they are reused "
                "as they are: delete the file or choose another --out to run them again",
                file=sys.stderr,
            )
    meta = {
        "seeds": list(seeds),
        "max_steps": steps,
        "planner": planner_description(choice),
        "num_samples": args.samples,
        "compare": comparisons(args.compare, steps),
    }
    report = write_report(out, specs, rows, conditions, meta, failures)
    print(f"report: {report} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    print_headline(specs, rows, failures)
    return 1 if failures else 0


def _episode_timeout(args: argparse.Namespace) -> float | None:
    """``--episode-timeout`` in seconds (None: no limit), by default the planner kind's."""
    if args.episode_timeout is None:
        return EPISODE_TIMEOUT_S[args.planner]
    return args.episode_timeout if args.episode_timeout > 0 else None


if __name__ == "__main__":
    sys.exit(main())
