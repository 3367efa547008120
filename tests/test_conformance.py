"""The conformance battery (mpcbuilder/testing.py): every built-in passes, broken ones fail."""

from __future__ import annotations

import jax.numpy as jnp
import pytest

from mpcbuilder import OCP, Empty, Primitive, iocp
from mpcbuilder._pytree import DTYPE, convert_fields, pytree_dataclass, static
from mpcbuilder.primitives import (
    AdaptiveCruise,
    ConstantSpeed,
    KinematicBicycle,
    LaneChange,
    LaneKeep,
    SurroundingVehicles,
)
from mpcbuilder.testing import (
    CHECKS,
    ConformanceError,
    check_primitive,
    default_state,
    make_case,
    run_check,
)


def _vehicles() -> SurroundingVehicles:
    # Active slots around the ego, so the constraint is evaluated, not masked.
    return SurroundingVehicles(
        x=jnp.arange(6.0) * 10.0 - 20.0,
        y=jnp.array([0.0, 4.0, 4.0, 8.0, 0.0, 4.0]),
        vx=jnp.full((6,), 20.0),
        vy=jnp.zeros(6),
        active=jnp.array([True, True, True, True, False, False]),
    )


TABLE_I = {
    "KinematicBicycle": KinematicBicycle(),
    "KinematicBicycle(trig=polynomial)": KinematicBicycle(trig="polynomial"),
    "LaneKeep": LaneKeep(y_ref=0.0),
    "LaneChange": LaneChange(
        y_ref=4.0, gap_x=[30.0, -25.0], gap_v=[22.0, 25.0], gap_active=[True, True]
    ),
    "ConstantSpeed": ConstantSpeed(v_ref=25.0),
    "AdaptiveCruise": AdaptiveCruise(x_lead=40.0, v_lead=18.0, brake_decel=4.0),
    "SurroundingVehicles": _vehicles(),
    "Empty": Empty(),
}


#: The Table I primitives that read the ego's states need the ego model as a partner.
NEEDS_EGO = {"LaneKeep", "LaneChange", "ConstantSpeed", "AdaptiveCruise", "SurroundingVehicles"}


@pytest.mark.parametrize("name", list(TABLE_I))
def test_table_i_primitives_pass(name):
    partners = [KinematicBicycle()] if name in NEEDS_EGO else None
    assert check_primitive(TABLE_I[name], partners=partners) == CHECKS


def test_no_hidden_partner():
    # Without partners, a primitive reading states it does not own fails only `compose`.
    for check in CHECKS[:-1]:
        run_check(check, LaneKeep(y_ref=0.0))
    with pytest.raises(ConformanceError, match=r"\[compose\].*owned by no primitive"):
        run_check("compose", LaneKeep(y_ref=0.0))


def test_composites_and_iocp_pass():
    lk = OCP(KinematicBicycle() + LaneKeep() + ConstantSpeed())
    lc = OCP(KinematicBicycle() + LaneChange() + ConstantSpeed() + _vehicles())
    check_primitive(lc.model)
    check_primitive(iocp(lk, lc).model)


@pytest.mark.parametrize("check", CHECKS)
def test_run_check_is_parametrisable(check):
    run_check(check, LaneKeep(y_ref=4.0), x={"y": 3.0}, partners=[KinematicBicycle()])


def test_default_state_covers_composite_and_takes_overrides():
    model = KinematicBicycle() + _vehicles()
    x = default_state(model, {"v": 12.0})
    assert set(x) == set(model.state_spec())
    assert float(x["v"]) == 12.0
    assert x["pv_x"].shape == (6,) and float(x["pv_x"][1]) == -10.0  # carried by the primitive
    assert all(a.dtype == DTYPE for a in x.values())
    # A primitive that only reads ego states gets them from the partner it is given.
    case = make_case(LaneKeep(), partners=[KinematicBicycle()])
    assert set(case.stage.x) == {"x", "y", "theta", "v"} and "theta" in case.stage.dx
    assert float(case.stage.dx["theta"]) != 0.0  # the bicycle's yaw rate, not a stand-in


# ----- broken primitives: the battery must catch each ---------------------------------
@pytree_dataclass
class WrongGLength(Primitive):
    name: str = static("wrong_g")

    def required_states(self):
        return {"y": ()}

    def inequality_names(self):
        return ("a", "b")

    def inequality(self, s):
        return jnp.stack([s.x["y"], -s.x["y"], s.x["y"] - 1.0])  # three, not two


@pytree_dataclass
class NaNCost(Primitive):
    name: str = static("nan_cost")

    def cost(self, s):
        return jnp.sqrt(-s.x["v"])  # NaN for any forward speed


@pytree_dataclass
class WrongDynamicsShape(Primitive):
    name: str = static("wrong_dyn")

    def state_spec(self):
        return {"z": ()}

    def dynamics(self, x, u):
        return {"z": jnp.zeros((2,), DTYPE)}


@pytree_dataclass
class DynamicsNotOwned(Primitive):
    name: str = static("steals_v")

    def dynamics(self, x, u):
        return {"v": u[0]}  # v belongs to the ego model


@pytree_dataclass
class VectorCost(Primitive):
    name: str = static("vector_cost")

    def cost(self, s):
        return jnp.stack([s.x["v"]])  # shape (1,), not ()


@pytree_dataclass
class PythonFloatLeaf(Primitive):
    v_max: float = 20.0  # never converted: a weakly typed Python float leaf
    name: str = static("python_float")

    def required_states(self):
        return {"v": ()}

    def inequality_names(self):
        return ("v_max",)

    def inequality(self, s):
        return jnp.stack([s.x["v"] - self.v_max])


@pytree_dataclass
class PythonBranch(Primitive):
    v_max: jnp.ndarray = 20.0
    name: str = static("branches")

    def __post_init__(self):
        convert_fields(self, ("v_max",))

    def cost(self, s):
        if s.x["v"] > self.v_max:  # Python control flow on a traced value
            return jnp.ones((), DTYPE)
        return jnp.zeros((), DTYPE)


@pytree_dataclass
class TransformsTwice(Primitive):
    limit_deg: jnp.ndarray = 10.0
    name: str = static("deg_to_rad")

    def __post_init__(self):
        # Converts on every construction, so unflatten converts again: a round-trip bug.
        object.__setattr__(self, "limit_deg", jnp.asarray(self.limit_deg, DTYPE) * 0.01745)

    def inequality_names(self):
        return ("delta_max",)

    def inequality(self, s):
        return jnp.stack([s.u[1] - self.limit_deg])


@pytree_dataclass
class StructureFromNumbers(Primitive):
    n: jnp.ndarray = 2.0  # should be static
    name: str = static("numeric_structure")

    def __post_init__(self):
        convert_fields(self, ("n",))

    def inequality_names(self):
        return tuple(f"c{i}" for i in range(int(self.n)))

    def inequality(self, s):
        return jnp.zeros((int(self.n),), DTYPE)


class NotAPytree(Primitive):
    name = "plain_class"


@pytree_dataclass
class ReadsUnownedState(Primitive):
    name: str = static("reads_lidar")

    def required_states(self):
        return {"lidar": (8,)}


@pytree_dataclass
class InfGradient(Primitive):
    name: str = static("inf_grad")

    def cost(self, s):
        return jnp.sqrt(jnp.abs(s.u[0] - 0.5))  # value 0 at the test input, gradient inf


BROKEN = [
    (WrongGLength(), "shapes", "declares 2"),
    (NaNCost(), "finite", "non-finite"),
    (WrongDynamicsShape(), "shapes", "dynamics()['z'] has shape (2,)"),
    (DynamicsNotOwned(), "shapes", "does not own"),
    (VectorCost(), "shapes", "cost() has shape (1,)"),
    (PythonFloatLeaf(), "dtypes", "weakly typed"),
    (PythonBranch(), "jit", "cannot be traced"),
    (TransformsTwice(), "pytree", "changed the values"),
    (StructureFromNumbers(), "structure", "changes when a number changes"),
    (NotAPytree(), "pytree", "not a registered pytree"),
    (ReadsUnownedState(), "compose", "owned by no primitive"),
    (InfGradient(), "gradients", "non-finite gradient"),
]


@pytest.mark.parametrize("p, check, fragment", BROKEN, ids=[type(p).__name__ for p, _, _ in BROKEN])
def test_broken_primitive_is_caught(p, check, fragment):
    with pytest.raises(ConformanceError) as info:
        check_primitive(p, partners=[KinematicBicycle()])  # most read the ego's states
    assert info.value.check == check, str(info.value)
    assert fragment in str(info.value)


def test_wrong_g_length_caught_by_its_own_check():
    with pytest.raises(ConformanceError, match=r"\[shapes\] 'wrong_g'"):
        run_check("shapes", WrongGLength())
    run_check("structure", WrongGLength())  # the other checks do not see it


def test_unknown_check_is_rejected():
    with pytest.raises(ValueError, match="unknown check"):
        run_check("speed", LaneKeep())
