"""The fixture a primitive is checked on: the composite, its default state, the test stage.

:func:`make_case` composes the primitive with its ``partners``, fills a state covering
every state the composite owns or reads (:func:`default_state`), picks inputs in its
input space (:func:`default_inputs`) and builds the :class:`Case` every check reads;
a failure is a :class:`ConformanceError` naming the check.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import jax.numpy as jnp
import numpy as np

from mpcbuilder._pytree import DTYPE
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


class ConformanceError(AssertionError):
    """A primitive failed a conformance check.

    Attributes:
      check: the name of the failing check (one of :data:`~mpcbuilder.testing.CHECKS`).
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


def evaluate(p: Primitive, s: Stage) -> dict[str, Any]:
    """What a check compares: ``p``'s dynamics, cost, ``g`` and ``h`` at stage ``s``."""
    return {
        "dynamics": p.dynamics(s.x, s.u),
        "cost": p.cost(s),
        "g": p.inequality(s),
        "h": p.equality(s),
    }


def fail(case_or_p: Case | Primitive, check: str, message: str) -> ConformanceError:
    """The error of ``check`` failing on the case's (or the given) primitive."""
    p = case_or_p.primitive if isinstance(case_or_p, Case) else case_or_p
    return ConformanceError(check, _name(p), message)
