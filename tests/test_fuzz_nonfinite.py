"""Fuzz the public entry points with finite and non-finite observations and parameters.

Whatever comes in: never a NaN control, never "feasible" on non-finite data, and every
refusal is a ValueError or TypeError whose message names what is wrong.
"""

from __future__ import annotations

import collections

import hypothesis.strategies as st
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from mpcbuilder import MPPI, OCP, Shooting, check_feasibility
from mpcbuilder.driving import Command, Observation
from mpcbuilder.primitives import ConstantSpeed, KinematicBicycle, LaneKeep

N = 6
STATES = ("x", "y", "theta", "v")
COUNTS: collections.Counter = collections.Counter()
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

finite = st.floats(-50.0, 50.0, allow_nan=False, width=32)
nonfinite = st.sampled_from([float("nan"), float("inf"), -float("inf")])


def corrupted(n: int):
    """``n`` finite floats, of which one is (about half the time) NaN or inf instead.
    (An explicit choice: hypothesis would otherwise favour the non-finite branch.)"""
    return st.tuples(
        st.lists(finite, min_size=n, max_size=n),
        st.none() | st.tuples(st.integers(0, n - 1), nonfinite),
    ).map(lambda a: [b if a[1] is None or i != a[1][0] else a[1][1] for i, b in enumerate(a[0])])


def _ocp(y_ref: float, v_ref: float) -> OCP:
    return OCP(KinematicBicycle() + LaneKeep(y_ref=y_ref) + ConstantSpeed(v_ref=v_ref), horizon=N)


def _refused(e: Exception, names: tuple[str, ...], kind: str) -> None:
    assert isinstance(e, (ValueError, TypeError)), repr(e)
    assert any(repr(n) in str(e) or n in str(e) for n in names), str(e)
    COUNTS[f"{kind}: refused"] += 1


params = corrupted(2)  # y_ref, v_ref
x0s = corrupted(4).map(lambda v: dict(zip(STATES, v, strict=True)))
inputs = corrupted(2 * N)


@SETTINGS
@given(params, x0s, inputs)
def test_check_feasibility(p, x0, us):
    try:
        ocp = _ocp(*p)
    except ValueError as e:  # a NaN reference: refused at construction, named
        _refused(e, ("y_ref", "v_ref"), "feasibility")
        return
    prev = np.asarray(us, np.float32).reshape(N, 2)
    f = check_feasibility(ocp, x0, prev)
    data = np.concatenate([np.asarray(list(x0.values()), np.float32), prev.ravel()])
    if not np.isfinite(data).all():
        assert not bool(f.feasible)
        v = f.violation(ocp)
        assert v.kind == "finiteness" and "finite[" in v.constraint
        COUNTS["feasibility: non-finite reported"] += 1
    else:
        COUNTS["feasibility: finite checked"] += 1


MPPI_SOLVER = MPPI(num_samples=32)
SHOOTING = Shooting(num_iters=2)


@pytest.mark.parametrize("solver", [MPPI_SOLVER, SHOOTING], ids=["MPPI", "Shooting"])
@SETTINGS
@given(p=params, x0=x0s)
def test_solver_step(solver, p, x0):
    kind = type(solver).__name__
    try:
        ocp = _ocp(*p)
    except ValueError as e:
        _refused(e, ("y_ref", "v_ref"), kind)
        return
    try:
        r, _ = solver.step(ocp, solver.init(ocp), x0)
    except (ValueError, TypeError) as e:
        bad = tuple(k for k, v in x0.items() if not np.isfinite(v))
        assert bad, f"refused finite data: {e}"
        _refused(e, tuple(f"x0[{k!r}]" for k in bad), kind)
        return
    assert np.isfinite(np.asarray(r.u)).all(), (p, x0, r.u)
    COUNTS[f"{kind}: solved"] += 1


BUILDER = None


def _builder():
    global BUILDER
    if BUILDER is None:
        from mpcbuilder.driving.envs.highway_setup import highway_builder

        # K = 256 as the suite's highway loops: their compiled steps are shared (K = 64
        # compiled a set for this file alone, ~10 s); K plays no part in what is checked.
        BUILDER = highway_builder(num_samples=256)
    return BUILDER


@SETTINGS
@given(
    ego=corrupted(4),
    vehicles=st.integers(1, 12).flatmap(corrupted).map(lambda v: v[: len(v) // 4 * 4]),
    command=st.sampled_from([Command.IDLE, Command.LANE_LEFT, Command.LANE_RIGHT]),
)
def test_builder_step(ego, vehicles, command):
    try:
        obs = Observation(
            0.0, ego=ego, vehicles=np.asarray(vehicles).reshape(-1, 4), lane_centers=(0, 4, 8)
        )
    except ValueError as e:
        _refused(e, ("Observation.ego", "Observation.vehicles"), "MPCBuilder")
        return
    builder = _builder()
    builder.reset(obs)
    u, _ = builder.step(obs, command)
    assert np.isfinite(np.asarray(u)).all(), (ego, vehicles, u)
    COUNTS["MPCBuilder: stepped"] += 1


def test_zz_both_branches_were_fuzzed():
    """Runs last in this file: every entry point saw finite and non-finite data."""
    if not COUNTS:
        pytest.skip("run with the fuzz tests above")
    print("\nfuzz counts:", dict(sorted(COUNTS.items())))
    for kind in ("MPPI", "Shooting", "MPCBuilder"):
        assert COUNTS[f"{kind}: refused"] > 0
    assert COUNTS["feasibility: finite checked"] and COUNTS["feasibility: non-finite reported"]
    assert COUNTS["MPPI: solved"] and COUNTS["Shooting: solved"] and COUNTS["MPCBuilder: stepped"]
