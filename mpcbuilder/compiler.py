"""The XLA options the library compiles its own programs with (per executable, never global).

Why: XLA:CPU hands some fusions to YNNPACK by default, reductions over a short minor axis
among them (the per-sample constraint counts under MPPI's ``vmap``, shape ``(K, n)``).
Each becomes a kernel of its own, and when the sums are written as adds instead, XLA's
loop emitter outlines the repeated column reads and LLVM no longer vectorises the stage
kernel at all. With YNNPACK fusions off, XLA fuses the reductions into the stage's one
elementwise kernel and vectorises it. Measured on the 2-core CI machine class pinned to
one core, ``python -m benchmarks --cpus 0 --cases paper`` and the same with
``--xla-defaults``: the MPPI step on the paper's OCP took 0.66 / 1.98 / 7.41 ms at
K = 1024 / 4096 / 16384 with these options and 0.91 / 3.26 / 13.4 ms without.

The options go to ``jax.jit(..., compiler_options=...)`` of the library's jitted steps
only, so the rest of a user's program compiles as it would without mpcbuilder, and they
apply only where the default backend is a CPU. :data:`CPU_OPTIONS` may be edited (or
emptied) before the first step to compile with other options.
"""

from __future__ import annotations

import logging
from typing import Any

import jax

log = logging.getLogger(__name__)

#: DebugOptions overrides for XLA:CPU; the empty fusion-type list turns YNNPACK fusions off.
CPU_OPTIONS: dict[str, Any] = {"xla_cpu_experimental_ynn_fusion_type": ""}

_accepted: dict[tuple, bool] = {}


def _accepts(options: dict[str, Any]) -> bool:
    """Whether this jaxlib knows every option (an experimental one may be renamed)."""
    key = tuple(sorted(options.items()))
    if key not in _accepted:
        try:
            jax.jit(lambda x: x + 1, compiler_options=options).lower(1.0).compile()
            _accepted[key] = True
        except Exception as e:  # noqa: BLE001 - XLA reports an unknown option as it likes
            log.warning(
                "this jaxlib rejects the XLA options %s (%s); mpcbuilder compiles its steps "
                "with XLA's defaults, which are slower on CPU",
                options,
                e,
            )
            _accepted[key] = False
    return _accepted[key]


def compiler_options() -> dict[str, Any]:
    """The options for a library step on the current default backend (``{}`` off CPU)."""
    if jax.default_backend() != "cpu" or not CPU_OPTIONS:
        return {}
    options = dict(CPU_OPTIONS)
    return options if _accepts(options) else {}
