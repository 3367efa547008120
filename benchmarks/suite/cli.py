"""The suite's command line: pick the cases and peers, run them, print and write the results.

:func:`main` is what ``python -m benchmarks`` (after its XLA set-up, see
:mod:`benchmarks.__main__`) and ``python -m benchmarks.jit_suite`` call.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
import tempfile
import time
import traceback
from typing import Any

import benchmarks.suite
from benchmarks import machine
from benchmarks.peers import torch_mppi
from benchmarks.suite.cases_compile import child_first_step
from benchmarks.suite.harness import Context
from benchmarks.suite.registry import CASE_FUNCS, CASES, SLOW_CASES
from benchmarks.suite.settings import FULL, PEERS, QUICK, Settings
from benchmarks.suite.table import format_fits, format_table
from mpcbuilder import compiler, jit_cache


def _jsonable(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]


def peer_status(selected: tuple[str, ...], s: Settings) -> dict[str, dict[str, Any]]:
    """Which peers run in this session, and why the others do not."""
    out: dict[str, dict[str, Any]] = {}
    for name in PEERS:
        ok, why = True, ""
        if name not in selected:
            ok, why = False, "not selected (--peers)"
        elif name == "pytorch_mppi":
            ok, why = torch_mppi.pytorch_mppi_available()
        elif name == "torch_compile":
            ok, why = torch_mppi.available()
            if ok and not s.torch_compile_ks:
                ok, why = False, "off in --quick (cold compile ~15 s per K); run the full suite"
        out[name] = {"available": ok, "reason": why}
    return out


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run the selected cases; print the table; return (and maybe write) the JSON."""
    s = QUICK if args.quick else FULL
    if args.torch_compile_ks is not None:
        ks = tuple(int(x) for x in args.torch_compile_ks.split(",") if x)
        s = dataclasses.replace(s, torch_compile_ks=ks)
    if args.torch_threads and torch_mppi.torch is not None:
        torch_mppi.torch.set_num_threads(args.torch_threads)
    if args.cases:
        cases = tuple(c.strip() for c in args.cases.split(",") if c.strip())
        unknown = [c for c in cases if c not in CASE_FUNCS]
        if unknown:
            raise SystemExit(f"unknown cases {unknown}; choose from {list(CASE_FUNCS)}")
    else:
        cases = tuple(c for c in CASES if not (s.quick and c in SLOW_CASES))
    selected = tuple(args.peers.split(",")) if args.peers else PEERS
    if args.xla_defaults:
        compiler.CPU_OPTIONS.clear()
    if args.no_packing:
        jit_cache.PACK_MAX = -1
    info = machine.machine_info()
    info["library_xla_options"] = compiler.compiler_options()
    info["library_packing"] = f"leaves of up to {jit_cache.PACK_MAX} elements"
    if jit_cache.PACK_MAX < 0:
        info["library_packing"] = "off (one transfer per leaf)"
    peers = peer_status(selected, s)
    ctx = Context(s=s, peers=peers, case_total=len(cases))
    inductor_dir = None
    if peers["torch_compile"]["available"] and "TORCHINDUCTOR_CACHE_DIR" not in os.environ:
        # A fresh inductor cache, so torch.compile's compile time is the cold one a new
        # user sees, not a hit in the on-disk cache of an earlier run.
        inductor_dir = tempfile.mkdtemp(prefix="mpcb-inductor-")
        os.environ["TORCHINDUCTOR_CACHE_DIR"] = inductor_dir
        info["torch_inductor_cache"] = "fresh (cold compile)"
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    errors = {}

    def payload() -> dict[str, Any]:
        return {
            "suite": "mpcbuilder jit benchmark suite",
            "command": " ".join(
                [os.path.basename(sys.executable), "-m", "benchmarks", *sys.argv[1:]]
            ),
            "mode": "quick" if s.quick else "full",
            "started": started,
            "wall_s": time.perf_counter() - ctx.t_start,
            "machine": info,
            "load_average_end": machine.load_average(),
            "settings": dataclasses.asdict(s),
            "peers": peers,
            "cases_run": list(cases),
            "case_errors": errors,
            "rows": _jsonable(ctx.rows),
            "fits": ctx.fits,
            "extra": ctx.extra,
            "notes": ctx.notes,
        }

    for i, name in enumerate(cases, 1):
        ctx.case, ctx.case_index = name, i
        try:
            CASE_FUNCS[name](ctx)
        except Exception as e:  # noqa: BLE001 - one broken case must not lose the others
            errors[name] = f"{type(e).__name__}: {e}"
            ctx.notes.append(f"{name}: ERROR {errors[name]}")
            traceback.print_exc(file=sys.stderr)
        if args.json:  # written after every case, so an interrupted run keeps its results
            _write_json(args.json, payload())
    if inductor_dir is not None:
        shutil.rmtree(inductor_dir, ignore_errors=True)
        os.environ.pop("TORCHINDUCTOR_CACHE_DIR", None)
    result = payload()
    print(format_table(ctx.rows, info, peers, s))
    for line in format_fits(ctx.fits) + ctx.notes:
        print(line)
    print(f"total {result['wall_s']:.1f} s; load average at end {result['load_average_end']}")
    if args.json:
        _write_json(args.json, result)
        print(f"wrote {args.json}")
    return result


def _write_json(path: str, data: dict) -> None:
    tmp = f"{path}.tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=1, default=str)
    os.replace(tmp, path)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks", description=benchmarks.suite.__doc__.split("\n")[0]
    )
    ap.add_argument("--quick", action="store_true", help="under a minute on 2 cores")
    ap.add_argument("--json", metavar="PATH", help="write machine info and every row here")
    ap.add_argument("--cases", help=f"comma-separated subset of {','.join(CASES)}")
    ap.add_argument("--peers", help=f"comma-separated subset of {','.join(PEERS)}")
    ap.add_argument(
        "--torch-threads",
        type=int,
        default=None,
        help="torch.set_num_threads (default: torch's own choice)",
    )
    ap.add_argument(
        "--torch-compile-ks",
        default=None,
        help="K values for the torch.compile peer (e.g. 1024,4096); '' for none",
    )
    ap.add_argument(
        "--xla-flags",
        default=None,
        help="XLA_FLAGS for this run, applied before JAX starts (python -m benchmarks only); "
        "write --xla-flags=--xla_cpu_...",
    )
    ap.add_argument(
        "--cpus",
        default="all",
        metavar="LIST",
        help="pin the run to these cores before JAX starts, e.g. 0 (python -m benchmarks "
        "only; XLA:CPU then uses one thread per pinned core, see mpcbuilder.runtime)",
    )
    ap.add_argument(
        "--small-loop-bytes",
        default="auto",
        metavar="N",
        help="XLA:CPU compiles while loops touching fewer bytes than N as one kernel "
        "(python -m benchmarks only; see mpcbuilder.runtime.use_small_loop_kernels): 'auto' "
        "(default: every loop on one core, 64 KiB on more), a number, 'off', or 'keep' "
        "(leave XLA_FLAGS alone)",
    )
    ap.add_argument(
        "--xla-defaults",
        action="store_true",
        help="compile the library's steps and the fused reference with XLA's default options "
        "(mpcbuilder.compiler.CPU_OPTIONS emptied), to see what those options buy",
    )
    ap.add_argument(
        "--no-packing",
        action="store_true",
        help="the library's steps take every leaf as an argument of its own instead of "
        "packed into one buffer per dtype (mpcbuilder.jit_cache.Packing), to see what "
        "packing buys",
    )
    ap.add_argument("--child-first-step", type=int, default=None, help=argparse.SUPPRESS)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.child_first_step is not None:
        child_first_step(args.child_first_step)
        return 0
    run(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
