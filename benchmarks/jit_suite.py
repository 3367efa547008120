"""The jit benchmark suite's old address: ``python -m benchmarks.jit_suite`` and its names.

The suite lives in :mod:`benchmarks.suite` (one module per concept); this module keeps
``python -m benchmarks.jit_suite [options]`` (the same options as ``python -m
benchmarks``, without the XLA set-up that :mod:`benchmarks.__main__` does first) and
``from benchmarks.jit_suite import ...`` working for the names it used to define.
"""

from __future__ import annotations

import sys

from benchmarks.suite.cli import main, parser, peer_status, run
from benchmarks.suite.harness import (
    Context,
    LibraryRunner,
    add_point,
    measure,
    measure_point,
    memo_key,
)
from benchmarks.suite.registry import CASE_FUNCS, CASES, SLOW_CASES
from benchmarks.suite.settings import FULL, INTERLEAVED, LIBRARY, PEERS, QUICK, Settings
from benchmarks.suite.table import format_fits, format_table
from benchmarks.suite.timing import aot_compile, time_calls, time_interleaved

__all__ = [
    "CASES",
    "CASE_FUNCS",
    "FULL",
    "INTERLEAVED",
    "LIBRARY",
    "PEERS",
    "QUICK",
    "SLOW_CASES",
    "Context",
    "LibraryRunner",
    "Settings",
    "add_point",
    "aot_compile",
    "format_fits",
    "format_table",
    "main",
    "measure",
    "measure_point",
    "memo_key",
    "parser",
    "peer_status",
    "run",
    "time_calls",
    "time_interleaved",
]

if __name__ == "__main__":
    sys.exit(main())
