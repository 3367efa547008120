"""The benchmark peers compute the library's sample costs for the same inputs.

A race between MPPI implementations is meaningless unless they solve the same problem,
so each peer's per-sample cost ``Σ_k C_k`` is checked against ``OCP.mppi_cost`` on the
same perturbed input sequences, to 1e-3 relative. Three scenes: the benchmark's own
congested one, a tight one where the surrounding-vehicle ellipses and the lane-change
gaps are violated by many samples (so the indicator counts are really exercised), and
one with no vehicles (the peers' zero-slot branch). Peers that are not installed are
skipped with the reason.
"""

from __future__ import annotations

import sys
from pathlib import Path

# benchmarks/ is not an installed package (pyproject installs mpcbuilder and planner):
# `python -m pytest` finds it from the working directory, a bare `pytest` needs the root.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks.peers import jax_fused, numbers, numpy_mppi, torch_mppi
from benchmarks.problem import Scene, paper_problem, perturbed
from mpcbuilder import MPPI

RTOL = 1e-3
NUM = 256
U_PREV = np.array([0.4, -0.02], np.float32)  # non-zero: the k = 0 rate terms count


def _tight_scene() -> Scene:
    # Cars inside or at the edge of the 8 m x 3 m keep-out ellipse during the horizon.
    cars = np.array(
        [
            [7.0, 1.0, 22.0, 0.0],
            [-6.0, -0.5, 27.0, 0.0],
            [4.0, 3.0, 24.0, -0.5],
            [-9.0, 2.5, 28.0, 0.0],
            [12.0, 0.0, 18.0, 0.0],
            [0.0, 4.5, 25.0, -1.0],
        ],
        np.float32,
    )
    return Scene(*(np.ascontiguousarray(cars[:, j]) for j in range(4)))


SCENES = {
    "paper": lambda: paper_problem(),
    "tight": lambda: paper_problem(scene=_tight_scene()),
    "no_vehicles": lambda: paper_problem(n_slots=0),
}


@pytest.fixture(scope="module", params=list(SCENES))
def case(request):
    problem = SCENES[request.param]()
    samples = perturbed(problem, seed=7, num=NUM, nominal_scale=1.0)
    ocp, x0 = problem.ocp, problem.x0
    lib = jax.jit(jax.vmap(lambda us: ocp.mppi_cost(x0, us, jnp.asarray(U_PREV))))
    return request.param, problem, samples, np.asarray(lib(samples))


def _check(costs: np.ndarray, reference: np.ndarray) -> None:
    costs = np.asarray(costs, np.float64)
    rel = np.abs(costs - reference) / np.maximum(np.abs(reference), 1e-6)
    worst = int(np.argmax(rel))
    assert rel.max() <= RTOL, (
        f"{int((rel > RTOL).sum())} of {len(rel)} samples differ; worst #{worst}: "
        f"{costs[worst]} vs library {reference[worst]}"
    )


def test_scenes_exercise_the_indicators(case):
    name, problem, samples, lib = case
    # Costs carry mu = 100 per violated entry; a scene that never violates would let a
    # peer with a wrong constraint pass. The tight scene must violate the vehicles' one.
    traj = jax.jit(jax.vmap(lambda us: problem.ocp.rollout(problem.x0, us, U_PREV)))(samples)
    g = np.asarray(traj.g)
    assert (g > 0).any(), name
    if name == "tight":
        sv = [i for i, n in enumerate(problem.ocp.inequality_names()) if n.startswith("pv/")]
        assert (g[:, :, sv] > 0).any(axis=(1, 2)).mean() > 0.2


def test_numpy_peer_matches_library(case):
    _, problem, samples, lib = case
    _check(numpy_mppi.sample_costs(numbers(problem), samples, U_PREV), lib)


def test_jax_fused_peer_matches_library(case):
    _, problem, samples, lib = case
    _check(jax_fused.jitted_sample_costs(numbers(problem))(samples, U_PREV), lib)


def test_jax_fused_peer_matches_library_with_polynomial_trig():
    # The `trig` case: both compute sin/cos with mpcbuilder.trig.sincos.
    problem = paper_problem(trig="polynomial")
    samples = perturbed(problem, seed=11, num=NUM, nominal_scale=1.0)
    ocp, x0 = problem.ocp, problem.x0
    lib = jax.jit(jax.vmap(lambda us: ocp.mppi_cost(x0, us, jnp.asarray(U_PREV))))(samples)
    nums = numbers(problem)
    assert nums.trig == "polynomial"
    _check(jax_fused.jitted_sample_costs(nums)(samples, U_PREV), np.asarray(lib))
    # The costs agree to 1e-7 either way, so check the peer really computes it that way.
    args = (jax_fused.params(nums), jnp.asarray(samples), jnp.asarray(U_PREV))
    lowered = {
        trig: jax.jit(jax_fused.sample_costs, static_argnames="trig").lower(*args, trig=trig)
        for trig in ("xla", "polynomial")
    }
    assert "sine" in lowered["xla"].as_text()
    assert "sine" not in lowered["polynomial"].as_text()


def test_pytorch_mppi_peer_matches_library(case):
    ok, why = torch_mppi.pytorch_mppi_available()
    if not ok:
        pytest.skip(why)
    _, problem, samples, lib = case
    runner = torch_mppi.PytorchMPPIRunner(numbers(problem), NUM)
    _check(runner.sample_costs(samples, U_PREV), lib)


def test_torch_hand_step_costs_match_library(case):
    # The maths torch.compile compiles (run eagerly here: a cold compile takes ~15 s).
    ok, why = torch_mppi.available()
    if not ok:
        pytest.skip(why)
    _, problem, samples, lib = case
    _check(torch_mppi.hand_costs(numbers(problem), samples, U_PREV), lib)


def test_fused_step_is_the_library_step():
    # Same key, same noise layout: the whole MPPI step (not only the costs) agrees.
    problem = paper_problem()
    solver = MPPI(num_samples=128)
    state = solver.init(problem.ocp, key=3)
    fused = jax_fused.Runner(numbers(problem), 128, seed=3)
    for _ in range(3):
        result, state = solver.step(problem.ocp, state, problem.x0)
        np.testing.assert_allclose(fused.step(), np.asarray(result.u), rtol=1e-3, atol=1e-4)


def test_batched_costs_equal_the_per_sample_costs():
    # OCP.mppi_costs (scan outside, samples last) is vmap(OCP.mppi_cost), reorganised.
    from mpcbuilder import Penalty

    problem = SCENES["tight"]()  # many violated constraints: the counting is exercised
    ocp, x0 = problem.ocp, problem.x0
    samples = jnp.asarray(perturbed(problem, seed=3, num=64, nominal_scale=1.0))  # (K, N, 2)
    for penalty in (Penalty(), Penalty(quadratic=1.0), Penalty(count="any")):
        per_sample = jax.vmap(lambda us, p=penalty: ocp.mppi_cost(x0, us, U_PREV, p))(samples)
        batched = ocp.mppi_costs(x0, jnp.transpose(samples, (1, 2, 0)), U_PREV, penalty)
        np.testing.assert_allclose(np.asarray(batched), np.asarray(per_sample), rtol=1e-5)
