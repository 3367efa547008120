"""The scaling cases: latency against the horizon N and the vehicle slots, with growth fits."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks.problem import HORIZON
from benchmarks.suite.harness import Context, add_point, memo_key
from benchmarks.suite.settings import LIBRARY


def fit_growth(xs: list[float], ts: list[float], label: str) -> dict[str, Any]:
    """Least squares ``t = a + b x``, R², residuals, the local growth order, a verdict.

    Linear means R² ≥ 0.97 and every point within 15 % of its own value (or 5 % of the
    largest, for the small, overhead-dominated points) of the line. The local order is
    the log-log slope over the upper half of the x range (1 for linear growth once the
    fixed overhead no longer matters, 2 for quadratic), so a failed verdict says how.
    """
    x, t = np.asarray(xs, float), np.asarray(ts, float)
    if len(x) < 3:
        return {"label": label, "verdict": "too few points for a fit"}
    a_mat = np.stack([np.ones_like(x), x], axis=1)
    (a, b), *_ = np.linalg.lstsq(a_mat, t, rcond=None)
    pred = a + b * x
    ss_res = float(np.sum((t - pred) ** 2))
    ss_tot = float(np.sum((t - t.mean()) ** 2)) or 1e-30
    r2 = 1.0 - ss_res / ss_tot
    tol = np.maximum(0.15 * t, 0.05 * t.max())
    worst = float(np.max(np.abs(t - pred) / np.maximum(t, 1e-9)))
    upper = x >= np.median(x)
    pos = upper & (x > 0) & (t > 0)
    order = float(np.polyfit(np.log(x[pos]), np.log(t[pos]), 1)[0]) if pos.sum() >= 2 else None
    linear = r2 >= 0.97 and bool(np.all(np.abs(t - pred) <= tol))
    if linear:
        verdict = "linear"
    else:
        how = "superlinear" if order is not None and order > 1.2 else "irregular"
        verdict = f"NOT linear ({how}: R²={r2:.3f}, worst point {100 * worst:.0f}% off"
        verdict += f", local order {order:.2f})" if order is not None else ")"
    return {
        "label": label,
        "x": xs,
        "t_ms": ts,
        "intercept_ms": float(a),
        "slope_ms": float(b),
        "r2": r2,
        "max_rel_residual": worst,
        "local_order": order,
        "verdict": verdict,
    }


def _fit_rows(
    ctx: Context,
    key: str,
    label: str,
    xs: list[float],
    impls: tuple[str, ...],
    pick: Callable[[str], list[dict]],
) -> None:
    for impl in impls:
        rows = pick(impl)
        if len(rows) != len(xs) or any("min_ms" not in r for r in rows):
            continue
        # Fitted on the minimum: the least load-sensitive statistic on a shared machine;
        # the median fit is kept beside it.
        fit = fit_growth(xs, [r["min_ms"] for r in rows], label)
        fit["median_fit"] = fit_growth(xs, [r["median_ms"] for r in rows], label)
        ctx.fits[f"{key}/{impl}"] = fit


def case_scaling_n(ctx: Context) -> None:
    """Latency vs N at fixed K; fitted against K·N (and, for the paper case, the K sweep)."""
    k = ctx.s.scale_k
    for n in ctx.s.ns:
        add_point(ctx, ctx.s.scaling_peers if n != HORIZON else ("jax_fused",), k, n=n)
    xs = [float(k * n) for n in ctx.s.ns]
    _fit_rows(
        ctx,
        "vs_KN(N sweep)",
        "K·N",
        xs,
        (LIBRARY, "jax_fused"),
        lambda impl: [ctx.memo.get(memo_key(impl, k, n), {}) for n in ctx.s.ns],
    )
    ks = ctx.s.ks
    _fit_rows(
        ctx,
        "vs_KN(K sweep)",
        "K·N",
        [float(kk * HORIZON) for kk in ks],
        (LIBRARY, "jax_fused"),
        lambda impl: [ctx.memo.get(memo_key(impl, kk), {}) for kk in ks],
    )


def case_scaling_slots(ctx: Context) -> None:
    """Latency vs the number of vehicle slots at fixed K; fitted against slots."""
    k = ctx.s.scale_k
    for sl in ctx.s.slots:
        add_point(ctx, ctx.s.scaling_peers if sl != 6 else ("jax_fused",), k, slots=sl)
    _fit_rows(
        ctx,
        "vs_slots",
        "slots",
        [float(s) for s in ctx.s.slots],
        (LIBRARY, "jax_fused"),
        lambda impl: [ctx.memo.get(memo_key(impl, k, slots=sl), {}) for sl in ctx.s.slots],
    )
