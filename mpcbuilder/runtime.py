"""Process-level knobs: which cores a JAX process may use, XLA:CPU's loop kernels, and the
compile caches (:class:`StructureCache`, :func:`enable_persistent_cache`, re-exported).

Why this exists: XLA:CPU sizes its thread pool from the process's CPU affinity when the
backend starts, and splits elementwise kernels across that pool. An MPPI step is hundreds
of small kernels, so on a small machine the cross-core hand-offs can cost more than they
save. Measured on the 2-core CI machine class with one 1000-step demo episode
(``python examples/highway_demo.py --no-render --cpus first``, then ``--cpus all``): the
MPC Builder control step (K = 1024) took p50 1.51 ms pinned to one core and 1.83 ms on
both, while compiling the demo's 8 structures took 32.1 s and 22.3 s (XLA compiles in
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

from mpcbuilder.jit_cache import StructureCache, enable_persistent_cache

__all__ = [
    "StructureCache",
    "available_cpus",
    "enable_persistent_cache",
    "parse_cpus",
    "parse_loop_bytes",
    "use_cpus",
    "use_small_loop_kernels",
]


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


#: XLA:CPU's backend option: a ``while`` loop whose body XLA estimates to touch fewer bytes
#: than this is compiled as one native function instead of a sequence of thunks.
SMALL_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold"
#: The threshold on several cores: large enough for the unbatched rollout of one input
#: sequence (MPPI's nominal, the feasibility check) and for the sample rollout at small K,
#: small enough that a large-K rollout keeps XLA's thread pool.
SMALL_LOOP_BYTES = 65536
#: The threshold on one core, where a loop run as one kernel loses no parallelism: all.
ALL_LOOPS = 2**62


def parse_loop_bytes(spec: str | int | None) -> int | None:
    """``"auto"`` or None → None (:func:`use_small_loop_kernels`' default); ``"off"`` → 0;
    a number of bytes → that number.

    Raises:
      ValueError: on anything else, or a negative number.
    """
    if spec is None or isinstance(spec, int):
        value = spec
    elif spec.strip().lower() == "auto":
        value = None
    elif spec.strip().lower() == "off":
        value = 0
    else:
        try:
            value = int(spec)
        except ValueError:
            raise ValueError(
                f"bad loop byte threshold {spec!r}: use 'auto', 'off' or a number"
            ) from None
    if value is not None and value < 0:
        raise ValueError(f"loop byte threshold must be >= 0, got {value}")
    return value


def use_small_loop_kernels(max_bytes: int | None = None) -> str:
    """Have XLA:CPU compile small ``while`` loops (``lax.scan``) as single kernels.

    Why: by default XLA:CPU runs a loop whose body touches more than about 1 KiB as a
    sequence of thunks, one dispatch per fused kernel per iteration. An unbatched rollout
    is a few microseconds of arithmetic per step and ten or so kernels, so dispatch is
    most of its time, and every kernel is compiled on its own. The README's benchmark
    section measures what it buys (``python -m benchmarks --small-loop-bytes 0`` turns it
    off): latency at small K, and compile time.

    It is a process-wide XLA option (``XLA_FLAGS``, read when JAX's backend starts; no
    per-program form exists), so the library never sets it on its own: the demo and the
    benchmarks do, and users call this first thing in their own scripts (after
    :func:`use_cpus`, if they pin) if they want it. A loop it affects runs on one thread.

    Args:
      max_bytes: the threshold; 0 turns the hoisting off altogether. Default: every loop
        (:data:`ALL_LOOPS`) when this process may use one core, where one thread is all a
        loop gets anyway, else :data:`SMALL_LOOP_BYTES`.

    Returns:
      The ``XLA_FLAGS`` value afterwards.

    Raises:
      ValueError: on a negative threshold, or if ``XLA_FLAGS`` already sets another one.
      RuntimeError: if JAX's backend already started (XLA has read its flags then).
    """
    if max_bytes is None:
        max_bytes = ALL_LOOPS if len(available_cpus()) == 1 else SMALL_LOOP_BYTES
    if not isinstance(max_bytes, int) or max_bytes < 0:
        raise ValueError(f"max_bytes must be a non-negative int, got {max_bytes!r}")
    flags = os.environ.get("XLA_FLAGS", "").split()
    prefix = "--xla_backend_extra_options="
    extra = [f for f in flags if f.startswith(prefix)]
    options = dict(
        item.partition("=")[::2] for f in extra for item in f[len(prefix) :].split(",") if item
    )
    wanted = str(max_bytes)
    if options.get(SMALL_LOOP_OPTION, wanted) != wanted:
        raise ValueError(
            f"XLA_FLAGS already sets {SMALL_LOOP_OPTION}={options[SMALL_LOOP_OPTION]}; "
            f"not overriding it with {wanted}"
        )
    if _backend_started():
        raise RuntimeError(
            "use_small_loop_kernels() must run before the first JAX computation: XLA has "
            "already read its flags for this process"
        )
    options[SMALL_LOOP_OPTION] = wanted
    merged = prefix + ",".join(f"{k}={v}" for k, v in options.items())
    os.environ["XLA_FLAGS"] = " ".join([f for f in flags if not f.startswith(prefix)] + [merged])
    return os.environ["XLA_FLAGS"]
