"""The ⊕ laws (paper eq. 6-7), property-tested, and composition errors.

Laws: associativity of the composed values, dimension additivity, the empty primitive as
identity, and order changing only the order of the constraint vector. Numbers are drawn
by hypothesis; fixed structures are evaluated with the shared jitted evaluator (one
compile each), structures drawn by hypothesis are evaluated eagerly (a compile per new
structure would cost more than the eager evaluation).
"""

from __future__ import annotations

import functools

import chex
import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings

from mpcbuilder import OCP, Composite, CompositionError, Empty, Primitive, compose
from mpcbuilder._pytree import pytree_dataclass, static
from mpcbuilder.primitive import INPUTS
from mpcbuilder.primitives import (
    AdaptiveCruise,
    ConstantSpeed,
    KinematicBicycle,
    LaneChange,
    LaneKeep,
    SurroundingVehicles,
)

pytestmark = pytest.mark.usefixtures("strict_ranks")

LAWS = settings(max_examples=25, deadline=None)

finite = functools.partial(st.floats, allow_nan=False, allow_infinity=False, width=32)


@st.composite
def scenarios(draw):
    """Numbers for every primitive of the pool and for one stage."""
    f = lambda lo, hi: draw(finite(lo, hi))  # noqa: E731
    vec = lambda n, lo, hi: [f(lo, hi) for _ in range(n)]  # noqa: E731
    return {
        "ego": {"x": f(-50, 50), "y": f(-2, 10), "theta": f(-0.5, 0.5), "v": f(0, 35)},
        "odo": f(0, 60),
        "pv": (vec(2, -40, 40), vec(2, -2, 10), vec(2, 10, 35), vec(2, -1, 1)),
        "rear": (vec(3, -40, 40), vec(3, -2, 10), vec(3, 10, 35), vec(3, -1, 1)),
        "u": (f(-5, 5), f(-0.5, 0.5)),
        "u_prev": (f(-5, 5), f(-0.5, 0.5)),
        "t": f(0, 1),
        "l": (f(0.5, 3), f(0.5, 3)),
        "y_ref": f(-1, 9),
        "gap": (vec(2, -40, 40), vec(2, 10, 35)),
        "lead": (f(5, 80), f(0, 35)),
        "v_ref": f(10, 35),
        "odo_target": f(0, 60),
        "weights": vec(5, 0, 10),
    }


def pool(n, odometer):
    """One instance of each primitive kind, with distinct state names, from numbers ``n``."""
    return {
        "kbm": KinematicBicycle(l_f=n["l"][0], l_r=n["l"][1]),
        "lk": LaneKeep(y_ref=n["y_ref"], weights=n["weights"]),
        "lc": LaneChange(
            y_ref=n["y_ref"],
            gap_x=n["gap"][0],
            gap_v=n["gap"][1],
            gap_active=[True, False],
            weights=n["weights"],
        ),
        "cs": ConstantSpeed(v_ref=n["v_ref"]),
        "acc": AdaptiveCruise(x_lead=n["lead"][0], v_lead=n["lead"][1], brake_decel=4.0),
        "pv": SurroundingVehicles(n_slots=2, shape="euclidean", active=[True, True]),
        "rear": SurroundingVehicles(n_slots=3, name="rear", active=[True, False, True]),
        "odo": odometer(target=n["odo_target"]),
    }


def stage_for(n, prims, make_stage):
    """The stage with every state of the pool, ``dx`` from all of its dynamics."""
    x = dict(n["ego"], odo=n["odo"])
    for name in ("pv", "rear"):
        for suffix, values in zip(("x", "y", "vx", "vy"), n[name], strict=True):
            x[f"{name}_{suffix}"] = values
    return make_stage(compose(*prims.values()), x, n["u"], n["u_prev"], t=n["t"])


def eager(model, stage):
    return (
        model.cost(stage),
        model.inequality(stage),
        model.equality(stage),
        model.dynamics(stage.x, stage.u),
    )


# ----------------------------------------------------------------------------------------
# Associativity
# ----------------------------------------------------------------------------------------


@LAWS
@given(n=scenarios())
def test_associativity(n, odometer, make_stage, evaluate):
    p = pool(n, odometer)
    stage = stage_for(n, p, make_stage)
    a, b, c, d = p["kbm"], p["lc"], p["pv"], p["odo"]
    groupings = [
        ((a + b) + c) + d,
        a + (b + (c + d)),
        (a + b) + (c + d),
        compose(a, b, c, d),
        compose(a + b, c + d),
        sum([a, b, c, d], Empty()),  # the paper's Σ P_i, eq. (6)
    ]
    # ⊕ flattens: every grouping is the same structure, hence the same compiled values.
    treedef = jax.tree.structure(groupings[0])
    reference = evaluate(groupings[0], stage)
    for model in groupings[1:]:
        assert jax.tree.structure(model) == treedef
        chex.assert_trees_all_equal(evaluate(model, stage), reference)

    # ... and those values are eq. (7) built from the parts: J = Σ J_i, g, h concatenated.
    parts = [evaluate(q, stage) for q in (a, b, c, d)]
    cost, g, h, f = reference
    np.testing.assert_allclose(cost, sum(float(q[0]) for q in parts), rtol=1e-5, atol=1e-4)
    chex.assert_trees_all_equal(g, jnp.concatenate([q[1] for q in parts]))
    chex.assert_trees_all_equal(h, jnp.concatenate([q[2] for q in parts]))
    chex.assert_trees_all_equal(f, {k: v for q in parts for k, v in q[3].items()})


@LAWS
@given(n=scenarios())
def test_associativity_of_values_without_flattening(n, odometer, make_stage, evaluate):
    """Nested composites built directly (not via compose) give the same numbers."""
    p = pool(n, odometer)
    stage = stage_for(n, p, make_stage)
    a, b, c = p["kbm"], p["acc"], p["odo"]
    left = Composite((Composite((a, b)), c))
    right = Composite((a, Composite((b, c))))
    cost_l, g_l, h_l, f_l = evaluate(left, stage)
    cost_r, g_r, h_r, f_r = evaluate(right, stage)
    chex.assert_trees_all_close(cost_l, cost_r, rtol=1e-6, atol=1e-5)
    chex.assert_trees_all_equal((g_l, h_l, f_l), (g_r, h_r, f_r))
    assert left.state_spec() == right.state_spec()
    assert left.state_dim() == right.state_dim() == 5


# ----------------------------------------------------------------------------------------
# Dimensions add up
# ----------------------------------------------------------------------------------------

KINDS = ("kbm", "lk", "lc", "cs", "acc", "pv", "rear", "odo")


@LAWS
@given(n=scenarios(), kinds=st.lists(st.sampled_from(KINDS), unique=True, max_size=len(KINDS)))
def test_dimensions_add_up(n, kinds, odometer, make_stage):
    p = pool(n, odometer)
    parts = [p[k] for k in kinds]
    model = compose(*parts)

    assert model.state_dim() == sum(q.state_dim() for q in parts)
    assert model.n_g == sum(q.n_g for q in parts)
    assert model.n_h == sum(q.n_h for q in parts)
    assert len(model.state_spec()) == sum(len(q.state_spec()) for q in parts)
    expected_spec = {}
    for q in parts:
        expected_spec.update(q.state_spec())
    assert model.state_spec() == expected_spec
    assert model.inequality_names() == tuple(
        f"{q.name}/{c}" for q in parts for c in q.inequality_names()
    )

    # The arrays have the declared sizes (traced only, nothing is compiled).
    stage = stage_for(n, p, make_stage)
    cost, g, h, f = jax.eval_shape(eager, model, stage)
    assert cost.shape == () and cost.dtype == jnp.float32
    assert g.shape == (model.n_g,) and h.shape == (model.n_h,)
    assert {k: v.shape for k, v in f.items()} == model.state_spec()


def test_dimensions_of_the_paper_ocp():
    """KBM ⊕ LC ⊕ ACC ⊕ 6 PV slots: 4 + 24 states, 6 + 3 + 6 inequalities, no equality."""
    model = KinematicBicycle() + LaneChange() + AdaptiveCruise() + SurroundingVehicles()
    assert (model.state_dim(), model.n_g, model.n_h) == (28, 15, 0)


# ----------------------------------------------------------------------------------------
# The empty primitive is the identity
# ----------------------------------------------------------------------------------------


@LAWS
@given(n=scenarios())
def test_empty_is_the_identity(n, odometer, make_stage, evaluate):
    p = pool(n, odometer)
    stage = stage_for(n, p, make_stage)
    e = Empty()
    m = p["kbm"] + p["lk"] + p["odo"]
    variants = [
        e + m,
        m + e,
        compose(e, m, e, e),
        compose(m, Empty(name="other")),
        compose(p["kbm"], e, p["lk"], e, p["odo"]),
    ]
    reference = evaluate(m, stage)
    for v in variants:
        assert jax.tree.structure(v) == jax.tree.structure(m)
        assert v.members == m.members
        chex.assert_trees_all_equal(evaluate(v, stage), reference)


def test_empty_primitive_contributes_nothing(make_stage, evaluate):
    e = Empty()
    assert (e.state_dim(), e.n_g, e.n_h, e.state_spec(), e.required_states()) == (0, 0, 0, {}, {})
    stage = make_stage(KinematicBicycle(), {"x": 0.0, "y": 0.0, "theta": 0.0, "v": 1.0}, (0.0, 0.0))
    cost, g, h, f = evaluate(e, stage)
    assert float(cost) == 0.0 and f == {}
    chex.assert_shape((g, h), (0,))
    nothing = compose()
    assert nothing.members == () and nothing.name == "empty"
    assert compose(Empty(), Empty()).members == ()


# ----------------------------------------------------------------------------------------
# Order only permutes the constraint vector
# ----------------------------------------------------------------------------------------


@LAWS
@given(n=scenarios(), order=st.permutations(KINDS))
def test_order_only_permutes_the_constraint_vector(n, order, odometer, make_stage):
    p = pool(n, odometer)
    stage = stage_for(n, p, make_stage)
    base = compose(*(p[k] for k in KINDS))
    perm = compose(*(p[k] for k in order))
    cost_b, g_b, h_b, f_b = eager(base, stage)
    cost_p, g_p, h_p, f_p = eager(perm, stage)

    for names_b, v_b, names_p, v_p in (
        (base.inequality_names(), g_b, perm.inequality_names(), g_p),
        (base.equality_names(), h_b, perm.equality_names(), h_p),
    ):
        assert len(set(names_b)) == len(names_b)  # labels identify entries
        assert sorted(names_p) == sorted(names_b)
        # The same label carries the same number: a permutation, nothing else changed.
        by_name = dict(zip(names_b, np.asarray(v_b).tolist(), strict=True))
        assert dict(zip(names_p, np.asarray(v_p).tolist(), strict=True)) == by_name
        # Block order follows the order of the arguments.
        owners = [name.split("/")[0] for name in names_p]
        assert owners == sorted(owners, key=[p[k].name for k in order].index)

    np.testing.assert_allclose(cost_p, cost_b, rtol=1e-5, atol=1e-3)
    chex.assert_trees_all_equal(f_p, f_b)
    assert perm.state_spec() == base.state_spec()
    assert perm.state_dim() == base.state_dim()


def test_order_is_kept():
    kbm, lk, cs = KinematicBicycle(), LaneKeep(), ConstantSpeed()
    assert compose(kbm, lk, cs).members == (kbm, lk, cs)
    assert (cs + lk + kbm).members == (cs, lk, kbm)
    assert (kbm + lk + cs).name == "ego+lane_keep+constant_speed"


# ----------------------------------------------------------------------------------------
# Composition errors: raised by ⊕ itself, with a message that says what is wrong
# ----------------------------------------------------------------------------------------


@pytree_dataclass
class TwoSpeeds(Primitive):
    """A (wrong) primitive that owns ``v`` as a 2-vector."""

    name: str = static("two_speeds")

    def state_spec(self):
        return {"v": (2,)}


@pytree_dataclass
class ReadsLateralProfile(Primitive):
    """A (wrong) primitive that reads ``y`` as a 3-vector."""

    name: str = static("profile")

    def required_states(self):
        return {"y": (3,)}


@pytree_dataclass
class ThreeInputs(Primitive):
    """A primitive written for u = (a, delta, brake)."""

    name: str = static("brake_pedal")
    input_names = ("a", "delta", "brake")


def test_same_state_name_with_different_shapes():
    with pytest.raises(
        CompositionError,
        match=r"state 'pv_x' is claimed by both 'pv' and 'pv' "
        r"\(shapes \(2,\) and \(3,\)\)",
    ):
        _ = SurroundingVehicles(n_slots=2) + SurroundingVehicles(n_slots=3)
    with pytest.raises(
        CompositionError,
        match=r"state 'v' is claimed by both 'ego' and 'two_speeds' "
        r"\(shapes \(\) and \(2,\)\)",
    ):
        _ = KinematicBicycle() + TwoSpeeds()


def test_same_state_name_with_the_same_shape():
    with pytest.raises(
        CompositionError,
        match=r"state 'x' is claimed by both 'ego' and 'ego2' \(shape \(\)\); "
        r"each state must have exactly one owner",
    ):
        _ = KinematicBicycle() + KinematicBicycle(name="ego2")
    # The natural mistake: two task OCP models, each with its own ego model.
    kbm = KinematicBicycle()
    with pytest.raises(CompositionError, match=r"claimed by both 'ego' and 'ego'"):
        _ = (kbm + LaneKeep()) + (kbm + ConstantSpeed())
    # Two vehicle groups need two names; with distinct names they compose.
    with pytest.raises(CompositionError, match=r"'pv_x'"):
        compose(SurroundingVehicles(n_slots=2), SurroundingVehicles(n_slots=2))
    both = SurroundingVehicles(n_slots=2) + SurroundingVehicles(n_slots=2, name="rear")
    assert both.state_dim() == 16


def test_state_read_with_a_different_shape():
    with pytest.raises(
        CompositionError,
        match=r"'profile' reads state 'y' with shape \(3,\), but 'ego' owns it "
        r"with shape \(\)",
    ):
        _ = KinematicBicycle() + ReadsLateralProfile()


def test_disagreeing_input_spaces():
    with pytest.raises(CompositionError, match=r"disagree on the input space") as info:
        _ = KinematicBicycle() + LaneKeep() + ThreeInputs()
    assert "brake" in str(info.value) and "'ego'" in str(info.value)


def test_ocp_with_a_state_nobody_owns():
    with pytest.raises(
        CompositionError, match=r"states \['theta', 'v', 'y'\] are read but owned by no primitive"
    ):
        OCP(LaneKeep() + ConstantSpeed())
    with pytest.raises(CompositionError, match=r"\['v', 'x'\] are read but owned by no"):
        OCP(AdaptiveCruise())
    OCP(AdaptiveCruise() + KinematicBicycle())  # owned once composed with the ego model


def test_composition_errors_are_value_errors_raised_before_any_tracing():
    assert issubclass(CompositionError, ValueError)
    with pytest.raises(CompositionError, match="takes primitives"):
        compose(KinematicBicycle(), 3.0)
    with pytest.raises(TypeError):
        _ = KinematicBicycle() + 3.0
    # Raised by OCP construction from a tuple as well (it composes).
    with pytest.raises(CompositionError, match="claimed by both"):
        OCP((KinematicBicycle(), KinematicBicycle(name="ego2")))


def test_input_names_of_a_composite():
    assert (LaneKeep() + ConstantSpeed()).input_names == INPUTS  # both read u = (a, delta)
    assert (SurroundingVehicles() + Empty()).input_names is None  # never reads u
    assert (LaneKeep() + KinematicBicycle()).input_names == INPUTS
