"""``python -m benchmarks``: the jit benchmark suite (see :mod:`benchmarks.jit_suite`).

``--xla-flags`` and ``--cpus`` must reach XLA before JAX initialises its backend, so they
are applied here, before the suite (and with it JAX) is imported.
"""

from __future__ import annotations

import os
import sys


def _apply_xla_flags(argv: list[str]) -> None:
    for i, arg in enumerate(argv):
        if arg == "--xla-flags" and i + 1 < len(argv):
            os.environ["XLA_FLAGS"] = argv[i + 1]
        elif arg.startswith("--xla-flags="):
            os.environ["XLA_FLAGS"] = arg.split("=", 1)[1]


def _apply_cpus(argv: list[str]) -> None:
    for i, arg in enumerate(argv):
        spec = None
        if arg == "--cpus" and i + 1 < len(argv):
            spec = argv[i + 1]
        elif arg.startswith("--cpus="):
            spec = arg.split("=", 1)[1]
        if spec is not None:
            from mpcbuilder.runtime import use_cpus

            use_cpus(spec)


if __name__ == "__main__":
    _apply_xla_flags(sys.argv[1:])
    _apply_cpus(sys.argv[1:])
    from benchmarks.jit_suite import main

    sys.exit(main())
