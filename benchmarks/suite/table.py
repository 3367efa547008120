"""The suite's printed report: the table of rows and the lines of the growth fits."""

from __future__ import annotations

import math
from typing import Any

from benchmarks import machine
from benchmarks.suite.harness import fmt_point
from benchmarks.suite.settings import Settings


def _f(v: Any, unit: str = "", nd: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return f"{v:.{nd}f}{unit}"
    return str(v)


def format_table(rows: list[dict], info: dict, peers: dict, s: Settings) -> str:
    """The human-readable table (one line per implementation and point)."""
    head = (
        "case",
        "point",
        "impl",
        "trace+lower",
        "compile",
        "median",
        "min",
        "max",
        "reps",
        "lib÷impl",
    )
    lines = []
    body = []
    for r in rows:
        ratio = r.get("lib_over_this")
        point = fmt_point(r["point"])
        if "error" in r:
            body.append((r["case"], point, r["impl"], "ERROR", r["error"][:60], "", "", "", "", ""))
            continue
        body.append(
            (
                r["case"],
                point,
                r["impl"],
                _f(r.get("trace_lower_s"), " s"),
                _f(r.get("compile_s"), " s"),
                _f(r.get("median_ms"), " ms", 3),
                _f(r.get("min_ms"), " ms", 3),
                _f(r.get("max_ms"), " ms", 3),
                _f(r.get("reps")),
                _f(ratio, "×") if ratio is not None else "",
            )
        )
    widths = [max(len(str(x)) for x in col) for col in zip(head, *body, strict=False)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines.append(f"machine: {machine.summary(info)}")
    lines.append(
        f"mode: {'quick' if s.quick else 'full'}; lib÷impl > 1 means the library is slower"
    )
    missing = [f"{k} ({v['reason']})" for k, v in peers.items() if not v["available"]]
    if missing:
        lines.append("peers skipped: " + "; ".join(missing))
    lines.append(fmt.format(*head))
    lines.append(fmt.format(*("-" * w for w in widths)))
    prev_case = None
    for b in body:
        if prev_case is not None and b[0] != prev_case:
            lines.append("")
        prev_case = b[0]
        lines.append(fmt.format(*b))
    return "\n".join(lines)


def format_fits(fits: dict) -> list[str]:
    out = []
    for name, f in fits.items():
        if "slope_ms" not in f:
            out.append(f"fit {name}: {f['verdict']}")
            continue
        unit = "per sample-step" if f["label"] == "K·N" else "per slot"
        per = f["slope_ms"] * 1e6 if f["label"] == "K·N" else f["slope_ms"] * 1e3
        per_unit = "ns" if f["label"] == "K·N" else "µs"
        out.append(
            f"fit {name}: t = {f['intercept_ms']:.3f} ms + {per:.2f} {per_unit} {unit} "
            f"(R²={f['r2']:.3f}, on min latency) -> {f['verdict']}; "
            f"median fit: {f['median_fit']['verdict']}"
        )
    return out
