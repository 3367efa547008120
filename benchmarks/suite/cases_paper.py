"""The cases on the paper's OCP: the K sweep against every peer, its variants, the iOCP."""

from __future__ import annotations

from benchmarks.problem import HORIZON, paper_iocp, paper_problem
from benchmarks.suite.harness import (
    Context,
    LibraryRunner,
    add_point,
    fmt_point,
    make_row,
    memo_key,
)
from benchmarks.suite.settings import LIBRARY, PEERS
from benchmarks.suite.timing import time_calls, time_interleaved


def case_paper(ctx: Context) -> None:
    """The paper's OCP, K sweep, every available peer."""
    for k in ctx.s.ks:
        add_point(ctx, PEERS, k)


def case_trig(ctx: Context) -> None:
    """The paper's OCP with the opt-in ``KinematicBicycle(trig="polynomial")``.

    Library and fused reference both compute sin/cos with :func:`mpcbuilder.trig.sincos`
    (same maths), next to the default rows of the ``paper`` case.
    """
    for k in ctx.s.ks:
        add_point(ctx, ("jax_fused",), k, trig="polynomial")


def case_lean(ctx: Context) -> None:
    """The paper's OCP with ``MPPI(predict=False)``: the step returns only what the fused
    reference returns (the input and the next solver state), without the rollout of the
    new nominal that the default result carries (its predicted trajectory and cost).
    """
    for k in ctx.s.ks:
        add_point(ctx, ("jax_fused",), k, predict=False)
        # The fused step is the paper case's program, found in JAX's in-memory cache here:
        # its compile was measured there, and this row's ~0 s would read as a result.
        fused = ctx.rows[-1]
        if fused["impl"] == "jax_fused":
            fused.update(trace_lower_s=None, trace_s=None, lower_s=None, compile_s=None)


def case_turned(ctx: Context) -> None:
    """The paper's OCP with ``SurroundingVehicles(heading="theta")`` against the default.

    The keep-out region of turned bodies (the ``turned_bodies`` option of the experiment)
    adds per slot and stage the bounding box of both bodies turned by their headings. The
    two steps are timed in alternation at each K, so ``over_plain_ocp`` (turned ÷ default
    median) is taken from the same seconds.
    """
    x0 = paper_problem().x0
    for k in ctx.s.iocp_ks:
        point = {"K": k, "N": HORIZON, "slots": 6}
        ctx.progress(f"{LIBRARY} turned bodies {fmt_point(point)}")
        runners = {
            name: LibraryRunner(paper_problem(heading=heading).ocp, x0, k)
            for name, heading in (("default", None), ("turned", "theta"))
        }
        lat = time_interleaved({n: r.step for n, r in runners.items()}, ctx.s)
        ratio = lat["turned"]["median_ms"] / lat["default"]["median_ms"]
        for name, runner in runners.items():
            extra = {"over_plain_ocp": ratio} if name == "turned" else {}
            impl = f"{LIBRARY} {name}"
            ctx.rows.append(
                make_row(ctx.case, point, impl, runner.compile_info, lat[name], **extra)
            )
        ctx.notes.append(f"turned K={k}: {ratio:.2f}x the default keep-out region's step")


def case_iocp(ctx: Context) -> None:
    """iOCP(LaneKeep → LaneChange), 6 vehicles: two state copies rolled out per sample."""
    for k in ctx.s.iocp_ks:
        point = {"K": k, "N": HORIZON, "slots": 6}
        ctx.progress(f"{LIBRARY} iOCP {fmt_point(point)}")
        x0 = paper_problem().x0
        try:
            runner = LibraryRunner(paper_iocp(), x0, k)
            row = make_row(
                ctx.case, point, LIBRARY, runner.compile_info, time_calls(runner.step, ctx.s)
            )
            plain = ctx.memo.get(memo_key(LIBRARY, k))
            if plain and "median_ms" in plain:
                row["over_plain_ocp"] = row["median_ms"] / plain["median_ms"]
                ctx.notes.append(
                    f"iocp K={k}: {row['over_plain_ocp']:.2f}x the plain OCP's step "
                    "(two state copies, the target's constraints as penalties)"
                )
        except Exception as e:  # noqa: BLE001
            row = make_row(ctx.case, point, LIBRARY, None, None, error=f"{type(e).__name__}: {e}")
        ctx.rows.append(row)
