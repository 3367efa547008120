"""``python -m benchmarks``: the jit benchmark suite (see :mod:`benchmarks.suite`).

``--xla-flags``, ``--cpus`` and ``--small-loop-bytes`` must reach XLA before JAX
initialises its backend, so they are applied here, before the suite (and with it JAX) is
imported.
"""

from __future__ import annotations

import os
import sys


def _option(argv: list[str], name: str) -> str | None:
    """The value of ``--name VALUE`` or ``--name=VALUE`` (the last one wins, as in argparse)."""
    value = None
    for i, arg in enumerate(argv):
        if arg == name and i + 1 < len(argv):
            value = argv[i + 1]
        elif arg.startswith(name + "="):
            value = arg.split("=", 1)[1]
    return value


if __name__ == "__main__":
    flags, cpus = _option(sys.argv[1:], "--xla-flags"), _option(sys.argv[1:], "--cpus")
    if flags is not None:
        os.environ["XLA_FLAGS"] = flags
    if cpus is not None:
        from mpcbuilder.runtime import use_cpus

        use_cpus(cpus)
    loops = _option(sys.argv[1:], "--small-loop-bytes") or "auto"
    if loops != "keep":
        from mpcbuilder.runtime import parse_loop_bytes, use_small_loop_kernels

        use_small_loop_kernels(parse_loop_bytes(loops))
    from benchmarks.suite.cli import main

    sys.exit(main())
