"""The suite's timer: interleaved rounds give every implementation the same calls."""

import dataclasses
import time

from benchmarks.jit_suite import QUICK, time_calls, time_interleaved


def test_interleaved_rounds_time_each_implementation_alike():
    s = dataclasses.replace(QUICK, warmup=1, min_reps=4, max_reps=6, min_time_s=0.0)
    calls = {"slow": 0, "fast": 0}
    order = []

    def make(name, seconds):
        def fn():
            calls[name] += 1
            order.append(name)
            time.sleep(seconds)

        return fn

    out = time_interleaved({"slow": make("slow", 0.004), "fast": make("fast", 0.0005)}, s)
    assert out["slow"]["reps"] == out["fast"]["reps"] == 4
    assert calls == {"slow": 5, "fast": 5}  # one warm-up each, then four rounds
    assert order[2:] == ["slow", "fast"] * 4  # alternating, after the warm-ups
    assert out["slow"]["min_ms"] >= 4.0 and out["slow"]["median_ms"] > out["fast"]["median_ms"]
    for stats in out.values():
        assert stats["min_ms"] <= stats["median_ms"] <= stats["max_ms"]


def test_time_calls_respects_the_repetition_cap():
    s = dataclasses.replace(QUICK, warmup=1, min_reps=1, max_reps=3, min_time_s=10.0)
    assert time_calls(lambda: None, s)["reps"] == 3
