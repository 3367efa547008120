"""The conformance checks, one function per property a primitive must have (:data:`CHECKS`).

Each check takes a :class:`~mpcbuilder.testing.case.Case` and raises a
:class:`~mpcbuilder.testing.case.ConformanceError` naming what is wrong;
:data:`CHECK_FNS` maps the names of :data:`CHECKS` to them, in the battery's order.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np

from mpcbuilder._pytree import DTYPE
from mpcbuilder.ocp import OCP
from mpcbuilder.primitive import Primitive
from mpcbuilder.testing.case import Case, evaluate, fail

CHECKS = ("structure", "pytree", "dtypes", "shapes", "finite", "jit", "gradients", "compose")


def _check_structure(case: Case) -> None:
    p = case.primitive
    if not isinstance(p, Primitive):
        raise fail(case, "structure", f"not a Primitive but a {type(p).__name__}")
    if not isinstance(p.name, str):
        raise fail(case, "structure", f"name must be a str, got {p.name!r}")
    for method in ("state_spec", "required_states"):
        spec = getattr(p, method)()
        if not isinstance(spec, dict):
            raise fail(case, "structure", f"{method}() must return a dict, got {spec!r}")
        for k, shape in spec.items():
            ok = isinstance(shape, tuple) and all(isinstance(d, int) and d >= 0 for d in shape)
            if not isinstance(k, str) or not ok:
                raise fail(
                    case,
                    "structure",
                    f"{method}() entry {k!r}: {shape!r} is not "
                    "a str name with a tuple-of-ints shape",
                )
    for method in ("inequality_names", "equality_names"):
        names = getattr(p, method)()
        if not isinstance(names, tuple) or not all(isinstance(n, str) for n in names):
            raise fail(case, "structure", f"{method}() must return a tuple of str")
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise fail(
                case,
                "structure",
                f"{method}() has duplicates {dup}: feasibility "
                "reports could not say which constraint failed",
            )

    # Structure must depend on static fields only: change every number and compare.
    def bump(leaf: Any) -> Any:
        is_number = isinstance(leaf, jax.Array | np.ndarray | float)
        if is_number and jnp.issubdtype(jnp.result_type(leaf), jnp.floating):
            return leaf + 1.0
        return leaf

    q = jax.tree.map(bump, p)
    for method in ("state_spec", "required_states", "inequality_names", "equality_names"):
        if getattr(p, method)() != getattr(q, method)():
            raise fail(
                case,
                "structure",
                f"{method}() changes when a number changes; "
                "structure must come from static fields only",
            )


def _check_pytree(case: Case) -> None:
    p = case.primitive
    leaves, treedef = jax.tree.flatten(p)
    if len(leaves) == 1 and leaves[0] is p:
        raise fail(
            case,
            "pytree",
            "not a registered pytree (decorate it with "
            "@pytree_dataclass): jit would treat the whole primitive as one leaf",
        )
    try:
        hash(treedef)
    except TypeError as e:
        raise fail(
            case,
            "pytree",
            f"treedef is not hashable (a static field holds an unhashable value): {e}",
        ) from e
    q = jax.tree.unflatten(treedef, leaves)
    if type(q) is not type(p):
        raise fail(case, "pytree", f"unflatten gave a {type(q).__name__}")
    if jax.tree.structure(q) != treedef:
        raise fail(case, "pytree", "unflatten gave a different structure")
    try:
        chex.assert_trees_all_equal(jax.tree.leaves(q), leaves)
        chex.assert_trees_all_equal(evaluate(q, case.stage), evaluate(p, case.stage))
    except AssertionError as e:
        raise fail(
            case,
            "pytree",
            "flatten/unflatten changed the values (does "
            f"__post_init__ transform numbers more than once?): {e}",
        ) from e


def _check_dtypes(case: Case) -> None:
    p = case.primitive
    for path, leaf in jax.tree_util.tree_flatten_with_path(p)[0]:
        where = jax.tree_util.keystr(path)
        if not isinstance(leaf, jax.Array | np.ndarray):
            raise fail(
                case,
                "dtypes",
                f"leaf {where} is a {type(leaf).__name__}, not an "
                "array; convert numbers in __post_init__ (convert_fields): a Python "
                "number is weakly typed and gives a different jit cache key",
            )
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            if leaf.dtype != DTYPE or getattr(leaf, "weak_type", False):
                raise fail(
                    case,
                    "dtypes",
                    f"leaf {where} has dtype {leaf.dtype}"
                    f"{' (weak)' if getattr(leaf, 'weak_type', False) else ''}, "
                    "expected strong float32",
                )
    out = evaluate(p, case.stage)
    out["initial_state"] = p.initial_state()
    for path, leaf in jax.tree_util.tree_flatten_with_path(out)[0]:
        if jnp.result_type(leaf) != DTYPE:
            raise fail(
                case,
                "dtypes",
                f"output {jax.tree_util.keystr(path)} has dtype "
                f"{jnp.result_type(leaf)}, expected float32",
            )


def _check_shapes(case: Case) -> None:
    p = case.primitive
    spec = p.state_spec()
    out = evaluate(p, case.stage)
    for k, v in out["dynamics"].items():
        if k not in spec:
            raise fail(
                case,
                "shapes",
                f"dynamics() returns {k!r}, which it does not own (state_spec: {sorted(spec)})",
            )
        if jnp.shape(v) != tuple(spec[k]):
            raise fail(
                case,
                "shapes",
                f"dynamics()[{k!r}] has shape {jnp.shape(v)}, declared {tuple(spec[k])}",
            )
    for k, v in p.initial_state().items():
        if k not in spec:
            raise fail(case, "shapes", f"initial_state() gives {k!r}, which it does not own")
        if np.broadcast_shapes(jnp.shape(v), tuple(spec[k])) != tuple(spec[k]):
            raise fail(
                case,
                "shapes",
                f"initial_state()[{k!r}] has shape {jnp.shape(v)}, declared {tuple(spec[k])}",
            )
    if jnp.shape(out["cost"]) != ():
        raise fail(case, "shapes", f"cost() has shape {jnp.shape(out['cost'])}, expected ()")
    for key, names in (("g", p.inequality_names()), ("h", p.equality_names())):
        if jnp.shape(out[key]) != (len(names),):
            method = "inequality" if key == "g" else "equality"
            raise fail(
                case,
                "shapes",
                f"{method}() has shape {jnp.shape(out[key])}, but "
                f"{method}_names() declares {len(names)} entries",
            )


def _check_finite(case: Case) -> None:
    out = evaluate(case.primitive, case.stage)
    out["initial_state"] = case.primitive.initial_state()
    try:
        chex.assert_tree_all_finite(out)
    except AssertionError as e:
        raise fail(case, "finite", f"non-finite output at the test stage: {e}") from e


def _check_jit(case: Case) -> None:
    p, s = case.primitive, case.stage
    eager = evaluate(p, s)
    try:
        compiled = jax.jit(evaluate)(p, s)
    except jax.errors.ConcretizationTypeError as e:
        raise fail(
            case,
            "jit",
            "cannot be traced: Python control flow on a traced "
            f"number? use jnp.where / lax.cond ({type(e).__name__})",
        ) from e
    try:
        chex.assert_trees_all_close(compiled, eager, rtol=1e-5, atol=1e-5)
    except AssertionError as e:
        raise fail(case, "jit", f"jit and eager disagree: {e}") from e


def _check_gradients(case: Case) -> None:
    p, s = case.primitive, case.stage

    def scalar(x, u, u_prev):
        out = evaluate(p, s._replace(x=x, u=u, u_prev=u_prev))
        dyn = sum((jnp.sum(v) for v in out["dynamics"].values()), jnp.zeros((), DTYPE))
        return out["cost"] + jnp.sum(out["g"]) + jnp.sum(out["h"]) + dyn

    grads = jax.grad(scalar, argnums=(0, 1, 2))(s.x, s.u, s.u_prev)
    try:
        chex.assert_tree_all_finite(grads)
    except AssertionError as e:
        raise fail(case, "gradients", f"non-finite gradient at the test stage: {e}") from e


def _check_compose(case: Case) -> None:
    model, h = case.model, case.horizon
    try:
        ocp = OCP(model, u_min=case.u_min, u_max=case.u_max, horizon=h, dt=case.stage.dt)
    except Exception as e:
        raise fail(case, "compose", f"not a valid OCP with its partners: {e}") from e
    us = jnp.tile(case.stage.u, (h, 1))
    x0 = case.stage.x

    @jax.jit
    def run(ocp: OCP, x0, us, u_prev):
        return ocp.rollout(x0, us, u_prev), ocp.mppi_cost(x0, us, u_prev)

    traj, mppi = run(ocp, x0, us, case.stage.u_prev)
    expected = {"cost": (h + 1,), "g": (h + 1, model.n_g), "h": (h + 1, model.n_h)}
    for key, shape in expected.items():
        if getattr(traj, key).shape != shape:
            raise fail(
                case,
                "compose",
                f"rollout {key} has shape {getattr(traj, key).shape}, expected {shape}",
            )
    for name, shape in ocp.state_spec().items():
        if traj.states[name].shape != (h + 1, *shape):
            raise fail(
                case,
                "compose",
                f"rollout state {name!r} has shape "
                f"{traj.states[name].shape}, expected {(h + 1, *shape)}",
            )
    try:
        chex.assert_tree_all_finite((traj, mppi))
    except AssertionError as e:
        raise fail(case, "compose", f"non-finite rollout of the composed OCP: {e}") from e


CHECK_FNS: dict[str, Callable[[Case], None]] = {
    "structure": _check_structure,
    "pytree": _check_pytree,
    "dtypes": _check_dtypes,
    "shapes": _check_shapes,
    "finite": _check_finite,
    "jit": _check_jit,
    "gradients": _check_gradients,
    "compose": _check_compose,
}
