"""Process-level CPU placement for XLA:CPU: which cores a JAX process may use.

Why this exists: XLA:CPU sizes its thread pool from the process's CPU affinity when the
backend starts, and splits elementwise kernels across that pool. An MPPI step is hundreds
of small kernels, so on a small machine the cross-core hand-offs can cost more than they
save. Measured on the 2-core CI machine class with one 1000-step demo episode
(``python examples/highway_demo.py --no-render --cpus first``, then ``--cpus all``): the
MPC Builder control step (K = 1024) took p50 1.77 ms pinned to one core and 2.52 ms on
both, while compiling the demo's 8 structures took 29.0 s and 19.8 s (XLA compiles in
parallel too). The solver alone shows the same in ``python -m benchmarks --cpus 0`` next
to a plain run. Pinning is also what keeps parallel episode workers from fighting over
cores.

Setting the affinity is the placement control JAX documents (there is no thread-count
option); it must happen before the first JAX computation of the process, which
:func:`use_cpus` checks. The library never calls it on its own: it changes the whole
process, so the entry points (the demo, the experiment, the benchmarks) offer it as an
option, and users call it first thing in their own scripts if they want it.

Example:
  >>> use_cpus("all")  # doctest: +SKIP
  (0, 1)
"""

from __future__ import annotations

import os
from collections.abc import Iterable


def available_cpus() -> tuple[int, ...]:
    """The cores this process may run on now (its affinity), sorted."""
    if not hasattr(os, "sched_getaffinity"):  # macOS, Windows: no affinity, all cores
        return tuple(range(os.cpu_count() or 1))
    return tuple(sorted(os.sched_getaffinity(0)))


def parse_cpus(spec: str | int | Iterable[int]) -> tuple[int, ...] | None:
    """``"all"`` → None; ``"first"`` → the first available core; ``"0"``, ``"0,2"``,
    ``"0-3"``, ``3`` or ``[0, 1]`` → sorted cores.

    Raises:
      ValueError: on an empty or malformed list.
    """
    if isinstance(spec, int):
        return (spec,)
    if isinstance(spec, str):
        text = spec.strip().lower()
        if text == "all":
            return None
        if text == "first":
            return available_cpus()[:1]
        cores: set[int] = set()
        for part in filter(None, (p.strip() for p in text.split(","))):
            lo, sep, hi = part.partition("-")
            try:
                first, last = int(lo), int(hi) if sep else int(lo)
            except ValueError:
                raise ValueError(
                    f"bad CPU list {spec!r}: use 'all', 'first', '0', '0,2' or '0-3'"
                ) from None
            if first < 0 or last < first:
                raise ValueError(f"bad CPU range {part!r} in {spec!r}")
            cores.update(range(first, last + 1))
    else:
        cores = {int(c) for c in spec}
    if not cores:
        raise ValueError(f"empty CPU list {spec!r}")
    return tuple(sorted(cores))


def _backend_started() -> bool:
    # JAX has no public query for this; the private one is used when present.
    from jax._src import xla_bridge

    started = getattr(xla_bridge, "backends_are_initialized", None)
    return bool(started()) if started is not None else False


def use_cpus(spec: str | int | Iterable[int]) -> tuple[int, ...]:
    """Restrict this process (and XLA:CPU's thread pool) to the cores ``spec`` names.

    Args:
      spec: ``"all"`` (leave the affinity as it is), or cores as :func:`parse_cpus` reads.

    Returns:
      The cores the process runs on afterwards.

    Raises:
      ValueError: if a named core is not available to this process.
      RuntimeError: if JAX's backend already started (its thread pool is sized then, so a
        later change would silently not apply to XLA).
    """
    cores = parse_cpus(spec)
    if cores is None:
        return available_cpus()
    if not hasattr(os, "sched_setaffinity"):
        raise RuntimeError("this platform has no CPU affinity control (os.sched_setaffinity)")
    missing = sorted(set(cores) - set(available_cpus()))
    if missing:
        raise ValueError(
            f"CPUs {missing} are not available; this process may use {list(available_cpus())}"
        )
    if _backend_started():
        raise RuntimeError(
            "use_cpus() must run before the first JAX computation: XLA:CPU has already "
            "sized its thread pool for this process"
        )
    os.sched_setaffinity(0, cores)
    return available_cpus()
