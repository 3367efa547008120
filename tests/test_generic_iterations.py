"""MPPI(iterations=n): several updates per call at the same start state."""

from __future__ import annotations

import numpy as np

from benchmarks.problem import paper_problem
from mpcbuilder import MPPI

P = paper_problem()


_SOLVERS: dict[int, MPPI] = {}


def _solve(n: int, seed: int):
    # One solver per n: each compiles once, the seeds are numbers.
    solver = _SOLVERS.setdefault(n, MPPI(num_samples=128, iterations=n))
    return solver.step(P.ocp, solver.init(P.ocp, seed), P.x0)


def test_iterations_one_is_the_default_step_bit_for_bit():
    a, sa = _solve(1, 3)
    solver = MPPI(num_samples=128)
    b, sb = solver.step(P.ocp, solver.init(P.ocp, 3), P.x0)
    for x, y in zip(
        (a.nominal, a.cost, a.min_cost, a.ess), (b.nominal, b.cost, b.min_cost, b.ess), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert MPPI().params.iterations == 1


def test_each_update_starts_from_the_last_one_and_never_loses_it():
    # Update n sees update n-1's nominal as its sample 0 (no shift), so its best sample is
    # at most that nominal's cost, and more updates lower the cost on this problem.
    costs = {n: [] for n in (1, 2, 4)}
    for seed in range(3):
        for n in (1, 2, 4):
            r, _ = _solve(n, seed)
            costs[n].append(float(r.cost))
        for n in (2, 3):
            r_prev, _ = _solve(n - 1, seed)
            r, _ = _solve(n, seed)
            assert float(r.min_cost) <= float(r_prev.cost) * (1 + 1e-5) + 1e-3
    assert np.mean(costs[4]) <= np.mean(costs[2]) <= np.mean(costs[1])
