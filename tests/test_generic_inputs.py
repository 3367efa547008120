"""Issue #13: the library for any control problem, not only the highway's u = (a, delta)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpcbuilder import MPPI, OCP, CompositionError, Primitive, Shooting, check_feasibility
from mpcbuilder import feasibility as feasibility_module
from mpcbuilder._pytree import convert_fields, pytree_dataclass, static
from mpcbuilder.driving import Observation
from mpcbuilder.primitives import ConstantSpeed, KinematicBicycle, LaneKeep
from mpcbuilder.solvers.mppi import MPPIParams
from mpcbuilder.solvers.shooting import ShootingParams
from mpcbuilder.testing import CHECKS, check_primitive


@pytree_dataclass
class Pendulum(Primitive):
    """A torque-driven pendulum whose angle is called ``phi`` (not the bicycle's theta)."""

    phi_ref: jax.Array = 0.0
    name: str = static("pendulum")
    input_names = ("torque",)
    input_bounds = ((-2.0,), (2.0,))

    def __post_init__(self) -> None:
        convert_fields(self, ("phi_ref",))

    def state_spec(self):
        return {"phi": (), "omega": ()}

    def dynamics(self, x, u):
        return {"phi": x["omega"], "omega": -9.81 * jnp.sin(x["phi"]) + u[0]}

    def cost(self, s):
        return (s.x["phi"] - self.phi_ref) ** 2 + 0.1 * s.x["omega"] ** 2 + 0.01 * s.u[0] ** 2


@pytree_dataclass
class SilentTorque(Primitive):
    """Reads u without declaring its input space: must be refused."""

    name: str = static("silent")

    def cost(self, s):
        return s.u[0] ** 2


X0 = {"phi": 0.5, "omega": 0.0}


def test_pendulum_passes_the_battery_without_a_bicycle():
    assert check_primitive(Pendulum()) == CHECKS


def test_bounds_come_from_the_model_or_are_required():
    ocp = OCP(Pendulum(), horizon=10)
    np.testing.assert_array_equal(ocp.u_min, [-2.0])
    assert ocp.n_u == 1 and ocp.input_names == ("torque",)
    assert OCP(Pendulum(), u_min=-1.0, u_max=1.0).u_max.shape == (1,)  # scalar for each
    with pytest.raises(ValueError, match=r"OCP\.u_min must have shape \(1,\)"):
        OCP(Pendulum(), u_min=(-1.0, -1.0), u_max=(1.0, 1.0))
    with pytest.raises(ValueError, match="u_min > u_max for input 'torque'"):
        OCP(Pendulum(), u_min=1.0, u_max=-1.0)
    for dt in (-0.1, 0.0, float("inf")):
        with pytest.raises(ValueError, match="'pendulum': dt must be a positive"):
            OCP(Pendulum(), dt=dt)
    with pytest.raises(ValueError, match="horizon must be a positive int"):
        OCP(Pendulum(), horizon=0)
    with pytest.raises(TypeError, match=r"OCP\.dt must be a number.*'fast'"):
        OCP(Pendulum(), dt="fast")
    with pytest.raises(ValueError, match="LaneKeep 'lane_keep'.y_ref is NaN"):
        LaneKeep(y_ref=float("nan"))


@pytree_dataclass
class Autonomous(Primitive):
    name: str = static("drift")

    def state_spec(self):
        return {"z": ()}

    def dynamics(self, x, u):
        return {"z": -x["z"]}


def test_no_declared_bounds_means_bounds_are_required():
    with pytest.raises(ValueError, match="'drift': u_min and u_max are required"):
        OCP(Autonomous())
    assert OCP(Autonomous(), u_min=[-1.0], u_max=[1.0]).n_u == 1


def test_undeclared_use_of_u_is_refused():
    with pytest.raises(CompositionError, match="'silent' reads the input u but declares no"):
        OCP(Pendulum() + SilentTorque())
    OCP(Pendulum() + Autonomous())  # a part that never reads u needs no declaration


def test_one_input_model_solves_with_default_solver_numbers():
    ocp = OCP(Pendulum(), horizon=10)
    mppi = MPPI(num_samples=64)
    r, _ = mppi.step(ocp, mppi.init(ocp), X0)
    assert r.u.shape == (1,) and np.isfinite(r.u).all()
    shooting = Shooting(num_iters=5)  # crashed inside jit with the 2-input default rate
    r, _ = shooting.step(ocp, shooting.init(ocp), X0)
    assert r.u.shape == (1,) and bool(r.loss <= r.losses[0])


def test_per_input_numbers_take_a_scalar_and_refuse_a_wrong_length():
    ocp = OCP(Pendulum(), horizon=10)
    MPPI(num_samples=16, noise_std=0.3).step(ocp, MPPI(num_samples=16).init(ocp), X0)
    with pytest.raises(ValueError, match=r"MPPI\.noise_std has shape \(2,\).*shape \(1,\)"):
        m = MPPI(num_samples=16, noise_std=(0.3, 0.1))
        m.step(ocp, m.init(ocp), X0)
    s = Shooting(num_iters=2, learning_rate=0.05)
    s.step(ocp, s.init(ocp), X0)
    with pytest.raises(ValueError, match=r"Shooting\.learning_rate has shape \(2,\)"):
        s = Shooting(num_iters=2, learning_rate=(0.3, 0.003))
        s.step(ocp, s.init(ocp), X0)


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"temperature": 0.0}, "temperature must be a positive"),
        ({"temperature": -1.0}, "temperature must be a positive"),
        ({"noise_std": (-1.0, 0.1)}, "noise_std must be a finite"),
        ({"noise_std": (float("inf"), 0.1)}, "noise_std must be a finite"),
        ({"num_samples": 0}, "num_samples must be an int >= 1"),
        ({"iterations": 0}, "iterations must be an int >= 1"),
        ({"min_ess": 2.0}, "min_ess must be in"),
    ],
)
def test_mppi_refuses_bad_parameters_at_construction(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        MPPIParams(**kwargs)
    with pytest.raises(ValueError, match=fragment):
        MPPI(**kwargs)


def test_shooting_refuses_bad_parameters_at_construction():
    for kwargs in ({"learning_rate": 0.0}, {"rho_g": -1.0}, {"num_iters": -1}):
        with pytest.raises(ValueError, match="ShootingParams"):
            ShootingParams(**kwargs)


# ----- non-finite and malformed measurements -------------------------------------------
HIGHWAY = OCP(KinematicBicycle() + LaneKeep(y_ref=0.0) + ConstantSpeed(v_ref=20.0), horizon=8)
EGO = {"x": 0.0, "y": 0.2, "theta": 0.0, "v": 20.0}


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_state_is_never_feasible_and_is_named(bad):
    f = check_feasibility(HIGHWAY, {**EGO, "y": bad}, np.zeros((8, 2), np.float32))
    assert not bool(f.feasible)
    v = f.violation(HIGHWAY)
    assert v.constraint == "ego/finite[y]" and v.kind == "finiteness" and v.step == 0
    prev = np.zeros((8, 2), np.float32)
    prev[3, 1] = bad
    v = check_feasibility(HIGHWAY, EGO, prev).violation(HIGHWAY)
    assert v.constraint == "input/finite[previous_inputs]"


def test_solvers_refuse_non_finite_x0_naming_the_state():
    for solver in (MPPI(num_samples=16), Shooting(num_iters=1)):
        state = solver.init(HIGHWAY)
        before = solver.compilations
        with pytest.raises(ValueError, match=r"x0\['theta'\] is not finite"):
            solver.step(HIGHWAY, state, {**EGO, "theta": float("nan")})
        assert solver.compilations == before  # refused before any compiled code ran
    with pytest.raises(ValueError, match="u_prev is not finite"):
        MPPI().init(HIGHWAY, u_prev=(0.0, float("nan")))


def test_opt_out_for_callers_inside_jit():
    solver = MPPI(num_samples=16)

    @jax.jit
    def step(state, x0):
        return solver.step(HIGHWAY, state, x0, check=False)[0].u

    assert np.isfinite(step(solver.init(HIGHWAY), EGO)).all()


def test_malformed_x0_is_named():
    solver = MPPI(num_samples=16)
    state = solver.init(HIGHWAY)
    with pytest.raises(ValueError, match=r"x0\['y'\] has shape \(3,\), but state 'y' of 'ego'"):
        solver.step(HIGHWAY, state, {**EGO, "y": [0.0, 1.0, 2.0]})
    with pytest.raises(TypeError, match=r"x0\['v'\] must be a number, got 'fast'"):
        solver.step(HIGHWAY, state, {**EGO, "v": "fast"})
    misspelt = {"x": 0.0, "y": 0.2, "thta": 0.0, "v": 20.0}
    with pytest.raises(ValueError, match="'theta' of 'ego' missing.*did you mean 'thta'"):
        solver.step(HIGHWAY, state, misspelt)


def test_observation_refuses_non_finite_fields():
    ok = {"time": 0.0, "ego": [0, 0, 0, 20], "vehicles": np.zeros((0, 4)), "lane_centers": [0]}
    Observation(**ok)
    for field, value, fragment in (
        ("ego", [0, float("nan"), 0, 20], r"ego\[1\]"),
        ("vehicles", [[1, 2, 3, float("inf")]], r"vehicles\[0, 3\]"),
        ("lane_centers", [0, float("nan")], r"lane_centers\[1\]"),
        ("lane_width", float("inf"), "lane_width"),
    ):
        with pytest.raises(ValueError, match=rf"Observation\.{fragment} is not finite"):
            Observation(**{**ok, field: value})


# ----- check_feasibility is compiled per structure ----------------------------------------
def test_check_feasibility_compiles_once_per_structure():
    cache = feasibility_module.CACHE
    prev = np.zeros((8, 2), np.float32)
    check_feasibility(HIGHWAY, EGO, prev)
    before = cache.compilations
    rng = np.random.default_rng(0)
    for _ in range(5):  # new numbers everywhere: references, x0, inputs
        ocp = OCP(
            KinematicBicycle() + LaneKeep(y_ref=rng.normal()) + ConstantSpeed(rng.normal()),
            horizon=8,
            dt=0.05 + 0.01 * rng.random(),
        )
        x0 = {k: float(v + rng.normal()) for k, v in EGO.items()}
        check_feasibility(ocp, x0, rng.normal(size=(8, 2)).astype(np.float32))
    assert cache.compilations == before
    check_feasibility(OCP(HIGHWAY.model, horizon=9), EGO, np.zeros((9, 2), np.float32))
    assert cache.compilations == before + 1  # a new structure compiles once


def test_check_feasibility_inside_jit_matches_eager():
    prev = jnp.asarray(np.random.default_rng(1).normal(size=(8, 2)), jnp.float32)
    eager = check_feasibility(HIGHWAY, EGO, prev)
    traced = jax.jit(check_feasibility)(HIGHWAY, EGO, prev)
    for a, b in zip(eager, traced, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
