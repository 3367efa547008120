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
import dataclasses
import sys
import time
from pathlib import Path

if __package__ in (None, ""):
    # Run as a script (python benchmarks/paper_table.py): make the repository importable.
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.experiment import cli  # noqa: E402
from benchmarks.experiment.cli import QUICK_STEPS, QUICK_WORKERS  # noqa: E402
from benchmarks.experiment.conditions import episode_specs  # noqa: E402
from benchmarks.experiment.runner import (  # noqa: E402
    RunSettings,
    code_fingerprint,
    load_records,
    run_experiment,
)
from benchmarks.experiment.seeds import LOCAL_LLM_SEEDS, QUICK_SEEDS, SEEDS  # noqa: E402
from benchmarks.experiment.summary import (  # noqa: E402
    comparisons,
    planner_description,
    print_headline,
)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring and :mod:`benchmarks.experiment.cli`)."""
    return cli.parse_args(argv, __doc__)


conditions_for = cli.conditions_for
_episode_timeout = cli.episode_timeout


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
    conditions = cli.conditions_for(args)
    choice = cli.planner_choice(args)
    specs = episode_specs(conditions, seeds, args.methods, steps, choice, args.samples, args.trig)
    if args.engine == "jax":  # the MPC methods in the program; LVLM2PID stays on highway-env
        specs = [s if s.method == "pid" else dataclasses.replace(s, engine="jax") for s in specs]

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
            episode_timeout_s=cli.episode_timeout(args),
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
            batch=args.batch,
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
        "trig": args.trig,
        "compare": comparisons(args.compare, steps),
    }
    report = write_report(out, specs, rows, conditions, meta, failures)
    print(f"report: {report} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    print_headline(specs, rows, failures)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
