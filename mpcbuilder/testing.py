"""A conformance battery that every primitive, built-in or user-written, must pass.

Like optax's shared optimizer tests: one set of checks, run on any :class:`Primitive`.
Run all of them with :func:`check_primitive`, or one at a time with :func:`run_check`
(which is what a ``pytest.mark.parametrize("check", CHECKS)`` test wants):

* ``structure``: names and shapes are well-formed, unique, and depend on static fields
  only (the same after every number is changed);
* ``pytree``: the primitive is a registered pytree with a hashable treedef, and
  flatten/unflatten gives an equal-structure, equal-valued primitive;
* ``dtypes``: numeric leaves are strongly typed float32 arrays (a Python float leaf is
  weakly typed and gives a different jit cache key), outputs are float32;
* ``shapes``: dynamics keys are owned states with their declared shapes, the cost is a
  scalar, ``g`` has ``len(inequality_names())`` entries and ``h`` ``len(equality_names())``;
* ``finite``: every output is finite at the test stage;
* ``jit``: compiled and eager evaluation agree (and the primitive traces at all, i.e. it
  does not branch in Python on a traced number);
* ``gradients``: outputs have finite gradients in the state and inputs (the shooting
  solver differentiates through every primitive);
* ``compose``: composed with the caller's ``partners`` (none by default) it makes a
  valid :class:`~mpcbuilder.OCP` whose compiled rollout and MPPI cost have the right
  shapes and are finite. A primitive that reads states it does not own (``LaneKeep``
  reads the ego's ``y``, ``theta``, ``v``) fails it unless ``partners`` own them: the
  battery never adds a hidden model.

Nothing here assumes the highway: the input space is the one the model declares
(``input_names``; one input if nothing declares any), the bounds of the ``compose``
check are the caller's ``u_min``/``u_max``, else the model's ``input_bounds``, else a
box of ``±1`` around the test input. The test stage is built from a default state (see
:func:`default_state`) that covers every state the composite owns or reads, which the
caller may override in part; derivatives of states no part integrates are zero.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np

from mpcbuilder._pytree import DTYPE
from mpcbuilder.ocp import OCP
from mpcbuilder.primitive import INPUTS, Array, Primitive, Stage, compose

#: Default values of the ego states in the test stage: slightly off the lane centre,
#: slightly yawed, at highway speed, so no term of a built-in cost is trivially zero.
EGO_TEST_STATE = {"x": 0.0, "y": 0.5, "theta": 0.02, "v": 20.0}
#: Any other state the primitive does not carry itself is filled with this value
#: (non-zero, so that e.g. a sqrt or a division in a user primitive is not hit at 0).
FILL_VALUE = 0.5
#: Default ``u_k`` and ``u_{k-1}`` for ``u = (a, delta)``: different, so rates are non-zero.
TEST_INPUT = (0.5, 0.02)
TEST_INPUT_PREV = (0.2, 0.01)

CHECKS = ("structure", "pytree", "dtypes", "shapes", "finite", "jit", "gradients", "compose")


class ConformanceError(AssertionError):
    """A primitive failed a conformance check.

    Attributes:
      check: the name of the failing check (one of :data:`CHECKS`).
      primitive: the failing primitive's name.
    """

    def __init__(self, check: str, primitive: str, message: str):
        super().__init__(f"[{check}] {primitive!r}: {message}")
        self.check = check
        self.primitive = primitive


@dataclasses.dataclass(frozen=True)
class Case:
    """The test fixture a primitive is checked on.

    Attributes:
      primitive: the primitive under test.
      model: the composite ``partners ⊕ primitive`` that supplies the state and ``dx``.
      stage: the test stage (composite state, inputs, derivative, ``t``, ``dt``).
      horizon: the horizon of the OCP built by the ``compose`` check.
      u_min, u_max: the input bounds of that OCP (None: the model's declared ones).
    """

    primitive: Primitive
    model: Primitive
    stage: Stage
    horizon: int
    u_min: Any = None
    u_max: Any = None


def _name(p: Any) -> str:
    return str(getattr(p, "name", type(p).__name__))


def _basename(state_name: str) -> str:
    # iOCP states are prefixed ("A/x", "B/v"): they get the ego defaults as well.
    return state_name.rsplit("/", 1)[-1]


def default_state(model: Primitive, x: Mapping[str, Any] | None = None) -> dict[str, Array]:
    """A state dict covering every state ``model`` owns or reads.

    Precedence: ``x``, then the values the model carries itself (``initial_state``, e.g.
    surrounding vehicles), then :data:`EGO_TEST_STATE` by name, then :data:`FILL_VALUE`.

    Args:
      model: the (composite) primitive.
      x: values to use instead of the defaults (entries the model does not know are kept).

    Returns:
      ``{name: float32 array of the declared shape}``.

    Example:
      >>> from mpcbuilder.primitives import KinematicBicycle, LaneKeep
      >>> x = default_state(KinematicBicycle() + LaneKeep(), {"v": 10.0})
      >>> sorted(x), float(x["v"]), float(x["y"])
      (['theta', 'v', 'x', 'y'], 10.0, 0.5)
    """
    x = dict(x or {})
    carried = model.initial_state()
    spec = {**model.required_states(), **model.state_spec()}
    out: dict[str, Array] = {}
    for name, shape in spec.items():
        if name in x:
            value = x[name]
        elif name in carried:
            value = carried[name]
        else:
            value = EGO_TEST_STATE.get(_basename(name), FILL_VALUE)
        out[name] = jnp.broadcast_to(jnp.asarray(value, DTYPE), tuple(shape))
    for name, value in x.items():
        out.setdefault(name, jnp.asarray(value, DTYPE))
    return out


def default_inputs(model: Primitive, u: Any = None, u_prev: Any = None) -> tuple[Array, Array]:
    """``(u_k, u_{k-1})`` for ``model``'s input space, defaults :data:`TEST_INPUT` (``_PREV``).

    Example:
      >>> from mpcbuilder.primitives import KinematicBicycle
      >>> default_inputs(KinematicBicycle())[0].shape
      (2,)
    """
    names = model.input_names
    if names is None:  # nothing reads u: one input, or as many as the caller gives
        names = ("u",) if u is None else tuple(f"u[{i}]" for i in range(np.size(u)))
    if tuple(names) == INPUTS:
        u0, up0 = TEST_INPUT, TEST_INPUT_PREV
    else:
        u0 = tuple(0.1 * (i + 1) for i in range(len(names)))
        up0 = tuple(0.05 * (i + 1) for i in range(len(names)))
    u = jnp.asarray(u0 if u is None else u, DTYPE)
    u_prev = jnp.asarray(up0 if u_prev is None else u_prev, DTYPE)
    return u, u_prev


def make_case(
    p: Primitive,
    x: Mapping[str, Any] | None = None,
    u: Any = None,
    u_prev: Any = None,
    *,
    partners: Sequence[Primitive] | None = None,
    horizon: int = 5,
    dt: float = 0.05,
    u_min: Any = None,
    u_max: Any = None,
) -> Case:
    """Build the fixture: ``partners ⊕ p``, its default state, and the test stage.

    Args:
      p: the primitive under test.
      x, u, u_prev: state entries and inputs to use instead of the defaults.
      partners: primitives composed before ``p`` to own the states it reads (default
        none); a partner that owns a state ``p`` owns itself is dropped.
      horizon: the horizon of the ``compose`` check's OCP.
      dt: ``Delta tau`` of the stage and of that OCP.
      u_min, u_max: input bounds of that OCP; default the model's declared
        ``input_bounds``, else ``±1`` around the test input.

    Raises:
      ConformanceError: (check ``compose``) if ``partners ⊕ p`` cannot be composed.
    """
    partners = () if partners is None else tuple(partners)
    try:
        owned = set(p.state_spec())
        partners = tuple(q for q in partners if not owned & set(q.state_spec()))
        model = compose(*partners, p)
    except Exception as e:  # any failure to compose is this check's failure
        raise ConformanceError("compose", _name(p), f"cannot compose with partners: {e}") from e
    xs = default_state(model, x)
    u_, up = default_inputs(model, u, u_prev)
    dt_ = jnp.asarray(dt, DTYPE)
    try:
        dx = model.dynamics(xs, u_)
    except Exception as e:
        raise ConformanceError("compose", _name(p), f"composite dynamics failed: {e!r}") from e
    # States nobody integrates (read, not owned) do not move: a zero derivative.
    dx = {**{n: jnp.zeros_like(v) for n, v in xs.items()}, **dx}
    if u_min is None and u_max is None and model.input_bounds is None:
        u_min, u_max = np.asarray(u_) - 1.0, np.asarray(u_) + 1.0
    # t = 2 dt rather than 0, so that time-dependent terms (predicted vehicles) move.
    stage = Stage(xs, u_, up, dx, jnp.asarray(2.0 * dt, DTYPE), dt_)
    return Case(p, model, stage, horizon, u_min, u_max)


def _evaluate(p: Primitive, s: Stage) -> dict[str, Any]:
    return {
        "dynamics": p.dynamics(s.x, s.u),
        "cost": p.cost(s),
        "g": p.inequality(s),
        "h": p.equality(s),
    }


def _fail(case_or_p: Case | Primitive, check: str, message: str) -> ConformanceError:
    p = case_or_p.primitive if isinstance(case_or_p, Case) else case_or_p
    return ConformanceError(check, _name(p), message)


# ----- the checks ------------------------------------------------------------------------
def _check_structure(case: Case) -> None:
    p = case.primitive
    if not isinstance(p, Primitive):
        raise _fail(case, "structure", f"not a Primitive but a {type(p).__name__}")
    if not isinstance(p.name, str):
        raise _fail(case, "structure", f"name must be a str, got {p.name!r}")
    for method in ("state_spec", "required_states"):
        spec = getattr(p, method)()
        if not isinstance(spec, dict):
            raise _fail(case, "structure", f"{method}() must return a dict, got {spec!r}")
        for k, shape in spec.items():
            ok = isinstance(shape, tuple) and all(isinstance(d, int) and d >= 0 for d in shape)
            if not isinstance(k, str) or not ok:
                raise _fail(
                    case,
                    "structure",
                    f"{method}() entry {k!r}: {shape!r} is not "
                    "a str name with a tuple-of-ints shape",
                )
    for method in ("inequality_names", "equality_names"):
        names = getattr(p, method)()
        if not isinstance(names, tuple) or not all(isinstance(n, str) for n in names):
            raise _fail(case, "structure", f"{method}() must return a tuple of str")
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise _fail(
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
            raise _fail(
                case,
                "structure",
                f"{method}() changes when a number changes; "
                "structure must come from static fields only",
            )


def _check_pytree(case: Case) -> None:
    p = case.primitive
    leaves, treedef = jax.tree.flatten(p)
    if len(leaves) == 1 and leaves[0] is p:
        raise _fail(
            case,
            "pytree",
            "not a registered pytree (decorate it with "
            "@pytree_dataclass): jit would treat the whole primitive as one leaf",
        )
    try:
        hash(treedef)
    except TypeError as e:
        raise _fail(
            case,
            "pytree",
            f"treedef is not hashable (a static field holds an unhashable value): {e}",
        ) from e
    q = jax.tree.unflatten(treedef, leaves)
    if type(q) is not type(p):
        raise _fail(case, "pytree", f"unflatten gave a {type(q).__name__}")
    if jax.tree.structure(q) != treedef:
        raise _fail(case, "pytree", "unflatten gave a different structure")
    try:
        chex.assert_trees_all_equal(jax.tree.leaves(q), leaves)
        chex.assert_trees_all_equal(_evaluate(q, case.stage), _evaluate(p, case.stage))
    except AssertionError as e:
        raise _fail(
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
            raise _fail(
                case,
                "dtypes",
                f"leaf {where} is a {type(leaf).__name__}, not an "
                "array; convert numbers in __post_init__ (convert_fields): a Python "
                "number is weakly typed and gives a different jit cache key",
            )
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            if leaf.dtype != DTYPE or getattr(leaf, "weak_type", False):
                raise _fail(
                    case,
                    "dtypes",
                    f"leaf {where} has dtype {leaf.dtype}"
                    f"{' (weak)' if getattr(leaf, 'weak_type', False) else ''}, "
                    "expected strong float32",
                )
    out = _evaluate(p, case.stage)
    out["initial_state"] = p.initial_state()
    for path, leaf in jax.tree_util.tree_flatten_with_path(out)[0]:
        if jnp.result_type(leaf) != DTYPE:
            raise _fail(
                case,
                "dtypes",
                f"output {jax.tree_util.keystr(path)} has dtype "
                f"{jnp.result_type(leaf)}, expected float32",
            )


def _check_shapes(case: Case) -> None:
    p = case.primitive
    spec = p.state_spec()
    out = _evaluate(p, case.stage)
    for k, v in out["dynamics"].items():
        if k not in spec:
            raise _fail(
                case,
                "shapes",
                f"dynamics() returns {k!r}, which it does not own (state_spec: {sorted(spec)})",
            )
        if jnp.shape(v) != tuple(spec[k]):
            raise _fail(
                case,
                "shapes",
                f"dynamics()[{k!r}] has shape {jnp.shape(v)}, declared {tuple(spec[k])}",
            )
    for k, v in p.initial_state().items():
        if k not in spec:
            raise _fail(case, "shapes", f"initial_state() gives {k!r}, which it does not own")
        if np.broadcast_shapes(jnp.shape(v), tuple(spec[k])) != tuple(spec[k]):
            raise _fail(
                case,
                "shapes",
                f"initial_state()[{k!r}] has shape {jnp.shape(v)}, declared {tuple(spec[k])}",
            )
    if jnp.shape(out["cost"]) != ():
        raise _fail(case, "shapes", f"cost() has shape {jnp.shape(out['cost'])}, expected ()")
    for key, names in (("g", p.inequality_names()), ("h", p.equality_names())):
        if jnp.shape(out[key]) != (len(names),):
            method = "inequality" if key == "g" else "equality"
            raise _fail(
                case,
                "shapes",
                f"{method}() has shape {jnp.shape(out[key])}, but "
                f"{method}_names() declares {len(names)} entries",
            )


def _check_finite(case: Case) -> None:
    out = _evaluate(case.primitive, case.stage)
    out["initial_state"] = case.primitive.initial_state()
    try:
        chex.assert_tree_all_finite(out)
    except AssertionError as e:
        raise _fail(case, "finite", f"non-finite output at the test stage: {e}") from e


def _check_jit(case: Case) -> None:
    p, s = case.primitive, case.stage
    eager = _evaluate(p, s)
    try:
        compiled = jax.jit(_evaluate)(p, s)
    except jax.errors.ConcretizationTypeError as e:
        raise _fail(
            case,
            "jit",
            "cannot be traced: Python control flow on a traced "
            f"number? use jnp.where / lax.cond ({type(e).__name__})",
        ) from e
    try:
        chex.assert_trees_all_close(compiled, eager, rtol=1e-5, atol=1e-5)
    except AssertionError as e:
        raise _fail(case, "jit", f"jit and eager disagree: {e}") from e


def _check_gradients(case: Case) -> None:
    p, s = case.primitive, case.stage

    def scalar(x, u, u_prev):
        out = _evaluate(p, s._replace(x=x, u=u, u_prev=u_prev))
        dyn = sum((jnp.sum(v) for v in out["dynamics"].values()), jnp.zeros((), DTYPE))
        return out["cost"] + jnp.sum(out["g"]) + jnp.sum(out["h"]) + dyn

    grads = jax.grad(scalar, argnums=(0, 1, 2))(s.x, s.u, s.u_prev)
    try:
        chex.assert_tree_all_finite(grads)
    except AssertionError as e:
        raise _fail(case, "gradients", f"non-finite gradient at the test stage: {e}") from e


def _check_compose(case: Case) -> None:
    model, h = case.model, case.horizon
    try:
        ocp = OCP(model, u_min=case.u_min, u_max=case.u_max, horizon=h, dt=case.stage.dt)
    except Exception as e:
        raise _fail(case, "compose", f"not a valid OCP with its partners: {e}") from e
    us = jnp.tile(case.stage.u, (h, 1))
    x0 = case.stage.x

    @jax.jit
    def run(ocp: OCP, x0, us, u_prev):
        return ocp.rollout(x0, us, u_prev), ocp.mppi_cost(x0, us, u_prev)

    traj, mppi = run(ocp, x0, us, case.stage.u_prev)
    expected = {"cost": (h + 1,), "g": (h + 1, model.n_g), "h": (h + 1, model.n_h)}
    for key, shape in expected.items():
        if getattr(traj, key).shape != shape:
            raise _fail(
                case,
                "compose",
                f"rollout {key} has shape {getattr(traj, key).shape}, expected {shape}",
            )
    for name, shape in ocp.state_spec().items():
        if traj.states[name].shape != (h + 1, *shape):
            raise _fail(
                case,
                "compose",
                f"rollout state {name!r} has shape "
                f"{traj.states[name].shape}, expected {(h + 1, *shape)}",
            )
    try:
        chex.assert_tree_all_finite((traj, mppi))
    except AssertionError as e:
        raise _fail(case, "compose", f"non-finite rollout of the composed OCP: {e}") from e


_CHECK_FNS: dict[str, Callable[[Case], None]] = {
    "structure": _check_structure,
    "pytree": _check_pytree,
    "dtypes": _check_dtypes,
    "shapes": _check_shapes,
    "finite": _check_finite,
    "jit": _check_jit,
    "gradients": _check_gradients,
    "compose": _check_compose,
}


def _run(name: str, case: Case) -> None:
    try:
        _CHECK_FNS[name](case)
    except ConformanceError:
        raise
    except Exception as e:  # a crash inside a check is a failure of that check
        raise _fail(case, name, f"raised {type(e).__name__}: {e}") from e


def run_check(
    check: str,
    p: Primitive,
    x: Mapping[str, Any] | None = None,
    u: Any = None,
    u_prev: Any = None,
    **case_kwargs: Any,
) -> None:
    """Run one check of the battery on ``p`` (for ``pytest.mark.parametrize``).

    Args:
      check: one of :data:`CHECKS`.
      p, x, u, u_prev, **case_kwargs: as for :func:`check_primitive`.

    Raises:
      ConformanceError: if the check fails.

    Example:
      >>> import pytest  # doctest: +SKIP
      >>> @pytest.mark.parametrize("check", CHECKS)  # doctest: +SKIP
      ... def test_my_primitive(check):
      ...     run_check(check, MyPrimitive())
    """
    if check not in _CHECK_FNS:
        raise ValueError(f"unknown check {check!r}; choose from {CHECKS}")
    _run(check, make_case(p, x, u, u_prev, **case_kwargs))


def check_primitive(
    p: Primitive,
    x: Mapping[str, Any] | None = None,
    u: Any = None,
    u_prev: Any = None,
    *,
    partners: Sequence[Primitive] | None = None,
    horizon: int = 5,
    dt: float = 0.05,
    u_min: Any = None,
    u_max: Any = None,
    checks: Sequence[str] = CHECKS,
) -> tuple[str, ...]:
    """Run the conformance battery on a primitive; raise at the first failure.

    Args:
      p: the primitive (built-in, composite, or user-written).
      x: state values to use instead of :func:`default_state`'s (partial is fine).
      u, u_prev: ``u_k`` and ``u_{k-1}`` instead of :data:`TEST_INPUT` (``_PREV``).
      partners: primitives that own the states ``p`` reads (default none: a primitive
        that reads states it does not own fails the ``compose`` check without them).
      horizon, dt: of the OCP the ``compose`` check builds and rolls out.
      u_min, u_max: that OCP's input bounds (default: declared by the model, else ``±1``
        around the test input).
      checks: which checks to run, default all of :data:`CHECKS`, in that order.

    Returns:
      The names of the checks that passed (all of ``checks``).

    Raises:
      ConformanceError: naming the failed check, the primitive, and what was wrong.

    Example:
      >>> from mpcbuilder.primitives import KinematicBicycle, LaneKeep
      >>> check_primitive(LaneKeep(y_ref=4.0), partners=[KinematicBicycle()])[:3]
      ('structure', 'pytree', 'dtypes')
    """
    unknown = [c for c in checks if c not in _CHECK_FNS]
    if unknown:
        raise ValueError(f"unknown checks {unknown}; choose from {CHECKS}")
    case = make_case(
        p, x, u, u_prev, partners=partners, horizon=horizon, dt=dt, u_min=u_min, u_max=u_max
    )
    for name in checks:
        _run(name, case)
    return tuple(checks)
