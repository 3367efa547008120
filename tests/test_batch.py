"""Batched solves (mpcbuilder.solvers.batch): equal to separate solves, compiled once."""

import doctest

import numpy as np
import pytest

import mpcbuilder.solvers.batch as batch_module
from mpcbuilder import MPPI, OCP, Shooting
from mpcbuilder.primitives import (
    ConstantSpeed,
    KinematicBicycle,
    LaneChange,
    LaneKeep,
    SurroundingVehicles,
)
from mpcbuilder.solvers.batch import BatchSolver, StructureMismatch, stack, stack_leaves

K, N, B = 64, 8, 3


def problem(i: int, rng: np.random.Generator, slots: int = 2):
    """Problem ``i``: one structure, its own numbers (reference, traffic, start)."""
    cars = SurroundingVehicles(
        x=rng.uniform(-20, 20, slots),
        y=rng.choice([0.0, 4.0, 8.0], slots),
        vx=rng.uniform(20, 28, slots),
        vy=np.zeros(slots),
        active=np.ones(slots, bool),
        n_slots=slots,
    )
    ocp = OCP(
        KinematicBicycle() + LaneKeep(y_ref=4.0 * (i % 3)) + ConstantSpeed(v_ref=20.0 + i) + cars,
        horizon=N,
    )
    x0 = {"x": 0.0, "y": float(rng.uniform(0, 8)), "theta": 0.0, "v": float(rng.uniform(20, 28))}
    return ocp, x0


def problems(seed: int, b: int = B):
    rng = np.random.default_rng(seed)
    return [problem(i, rng) for i in range(b)]


@pytest.mark.parametrize(
    "make_solver", [lambda: MPPI(num_samples=K), lambda: Shooting(num_iters=3)]
)
def test_batch_equals_separate_solves(make_solver):
    # Same key and warm start per problem -> the same inputs, step after step. Not bit for
    # bit: the batched program reduces over samples (and sums costs) in another order, so
    # float32 rounding differs in the last bits and grows a little through the warm start.
    solver = make_solver()
    batch = BatchSolver(solver)
    pairs = problems(0)
    stacked = stack([ocp for ocp, _ in pairs])
    x0s = [x0 for _, x0 in pairs]
    keys = [11, 12, 13]
    states = batch.init(stacked, keys)
    singles = [solver.init(ocp, key) for (ocp, _), key in zip(pairs, keys, strict=True)]
    for _ in range(3):
        results, states = batch.step(stacked, states, x0s)
        for i, (ocp, x0) in enumerate(pairs):
            result, singles[i] = solver.step(ocp, singles[i], x0)
            np.testing.assert_allclose(results.u[i], result.u, rtol=1e-4, atol=1e-5)
            np.testing.assert_allclose(results.nominal[i], result.nominal, rtol=1e-4, atol=1e-5)
    assert results.u.shape == (B, 2)
    # The problems do differ: a batch that solved problem 0 three times would fail above,
    # and its inputs would be equal here.
    assert not np.allclose(results.u[0], results.u[1])


def test_new_numbers_never_recompile_new_batch_size_does():
    batch = BatchSolver(MPPI(num_samples=K))
    for seed in range(3):  # every number redrawn each time
        pairs = problems(seed)
        stacked = stack([ocp for ocp, _ in pairs])
        states = batch.init(stacked, keys=[seed] * B)
        results, states = batch.step(stacked, states, [x0 for _, x0 in pairs])
        results, states = batch.step(stacked, states, stack_leaves([x0 for _, x0 in pairs]))
        assert np.all(np.isfinite(results.u))
    assert batch.compilations == 1
    pairs = problems(0, b=B + 1)  # B is part of the structure
    stacked = stack([ocp for ocp, _ in pairs])
    batch.step(stacked, batch.init(stacked), [x0 for _, x0 in pairs])
    assert batch.compilations == 2


def test_stack_refuses_mixed_structures():
    rng = np.random.default_rng(0)
    (a, _), (b, _) = problem(0, rng), problem(1, rng, slots=3)
    with pytest.raises(StructureMismatch, match="problem 1 .*n_slots=3 where problem 0 has 2"):
        stack([a, b])  # same primitives, another slot count
    change = OCP(KinematicBicycle() + LaneChange(y_ref=0.0) + ConstantSpeed(), horizon=N)
    with pytest.raises(StructureMismatch, match="problem 2 .*'LaneChange'"):
        stack([a, a, change])
    with pytest.raises(StructureMismatch, match="horizon 20 where problem 0 has 8"):
        stack([a, a.replace(horizon=20)])
    with pytest.raises(StructureMismatch, match=r"leaf \['y'\]: shape \(3,\)"):
        stack_leaves([{"y": np.zeros(2)}, {"y": np.zeros(3)}])
    with pytest.raises(ValueError, match="at least one"):
        stack([])


def test_stacked_gives_back_each_problem():
    pairs = problems(3)
    stacked = stack([ocp for ocp, _ in pairs])
    assert len(stacked) == B
    for i, (ocp, _) in enumerate(pairs):
        np.testing.assert_array_equal(stacked[i].model.parts()[1].y_ref, ocp.model.parts()[1].y_ref)
    with pytest.raises(ValueError, match="shape"):
        BatchSolver(MPPI(num_samples=K)).step(stacked, None, {"x": np.zeros(B + 1)})


def test_module_docstring_example_runs():
    assert doctest.testmod(batch_module).failed == 0
