"""The suite's timer: latency statistics, implementations timed in alternation, AOT compiles."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks.suite.settings import Settings


def _warm(fn: Callable[[], Any], s: Settings) -> None:
    t0 = time.perf_counter()
    fn()
    # A slow peer (seconds per step on a loaded box) gets one warm-up call, not five.
    for _ in range(s.warmup - 1 if time.perf_counter() - t0 < 0.2 else 0):
        fn()


def _stats(times: list[float]) -> dict[str, Any]:
    ms = np.asarray(times) * 1e3
    return {
        "median_ms": float(np.median(ms)),
        "min_ms": float(ms.min()),
        "max_ms": float(ms.max()),
        "reps": len(times),
    }


def time_calls(fn: Callable[[], Any], s: Settings) -> dict[str, Any]:
    """Latency statistics of ``fn()`` (which must block until its result is on the host)."""
    return time_interleaved({"fn": fn}, s)["fn"]


def time_interleaved(fns: dict[str, Callable[[], Any]], s: Settings) -> dict[str, dict]:
    """Latency statistics of several implementations timed in alternation.

    Round robin, one call of each per round, every implementation the same number of
    calls: a shared machine's speed drifts over seconds (other tenants, clock changes),
    and alternating makes the drift hit all of them alike, so their ratios stay honest
    even when the absolute numbers move. The time budget scales with the number of
    implementations.
    """
    for fn in fns.values():
        _warm(fn, s)
    times: dict[str, list[float]] = {name: [] for name in fns}
    m = len(fns)
    start = time.perf_counter()
    reps = 0
    while True:
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
        reps += 1
        elapsed = time.perf_counter() - start
        if reps >= s.max_reps or (elapsed >= s.max_time_s * m and reps >= 3):
            break
        if reps >= s.min_reps and elapsed >= s.min_time_s * m:
            break
    return {name: _stats(t) for name, t in times.items()}


def aot_compile(jitted: Any, *args: Any, **kwargs: Any) -> tuple[Any, dict[str, float]]:
    """Trace, lower and compile ``jitted`` for ``args``, timing each stage."""
    t0 = time.perf_counter()
    traced = jitted.trace(*args, **kwargs)
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    compiled = lowered.compile()
    t3 = time.perf_counter()
    return compiled, {"trace_s": t1 - t0, "lower_s": t2 - t1, "compile_s": t3 - t2}
