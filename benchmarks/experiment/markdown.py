"""Markdown cells: rates, intervals, numbers and table rows, formatted one way everywhere."""

from __future__ import annotations

import math
from typing import Any

from benchmarks.experiment.stats import Interval

__all__ = ["frac", "mean_ci", "num", "pct", "pct_ci", "row", "signed_frac"]


def pct(iv: Interval, digits: int = 1) -> str:
    if math.isnan(iv.estimate):
        return "–"
    return f"{100 * iv.estimate:.{digits}f}"


def pct_ci(iv: Interval, digits: int = 1) -> str:
    if math.isnan(iv.estimate):
        return "–"
    return f"[{100 * iv.low:.{digits}f}, {100 * iv.high:.{digits}f}]"


def mean_ci(iv: Interval, digits: int = 1) -> str:
    if math.isnan(iv.estimate):
        return "–"
    return f"{iv.estimate:.{digits}f} [{iv.low:.{digits}f}, {iv.high:.{digits}f}]"


def num(x: float, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    if isinstance(x, float) and math.isinf(x):
        return "∞"
    return f"{x:.{digits}f}"


def frac(k: int, n: int) -> str:
    return f"{k}/{n}"


def signed_frac(k: int, n: int) -> str:
    return f"{k:+d}/{n}" if k else f"0/{n}"


def row(*cells: Any) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"
