"""The MPC primitive P = (X, f, J, g, h) of the paper (eq. 8) and the operator ⊕ (eq. 6-7).

A primitive owns a (possibly empty) slice of the state, gives the dynamics of that slice
under the shared input ``u`` (the highway primitives' ``u = (a, delta)``), and contributes
a stage cost ``J``, inequality constraints ``g <= 0`` and equality constraints ``h == 0``.
Every function is evaluated per horizon step ``k`` on a :class:`Stage`, which gives access
to the whole composite state, the input ``u_k``, the previous input ``u_{k-1}`` (for the
rate terms of Table I) and the composite state derivative ``f(x_k, u_k)`` (for
``theta_dot``).

Concrete primitives are frozen pytree dataclasses (see :mod:`mpcbuilder._pytree`): numbers
are leaves, names and dimensions are static.

``compose(p1, ..., pM)`` is the primitive with X = X_1 × ... × X_M, f = f_1 × ... × f_M,
J = Σ J_i, and g, h the concatenation of the parts' constraints, in order. Nested
compositions are flattened and empty primitives dropped, so ⊕ is associative and has the
empty primitive as identity *structurally*, not only numerically.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

import jax.numpy as jnp

from mpcbuilder._pytree import DTYPE, pytree_dataclass, static
from mpcbuilder.stage import (  # noqa: F401  (re-exported: primitives import them from here)
    DELTA,
    INPUTS,
    U_MAX,
    U_MIN,
    A,
    Array,
    MissingStateError,
    Shape,
    Stage,
    State,
    _missing_message,
)


class Primitive:
    """Base class of every MPC primitive.

    Subclasses are ``@pytree_dataclass`` classes with a static ``name`` field. They override
    what they contribute; the defaults describe the empty primitive (no state, zero cost, no
    constraints). Structure methods (``state_spec``, ``*_names``) must depend on static
    fields only, because they are evaluated at composition time, outside ``jit``.

    **The input space.** There is no built-in input vector: ``u`` is whatever the
    primitives of an OCP declare. A primitive that reads ``u`` or ``u_prev`` (in
    ``dynamics``, ``cost``, ``inequality`` or ``equality``) must say which inputs it is
    written for, as class attributes:

    * ``input_names``: a tuple of names, one per entry of ``u``, e.g. ``("a", "delta")``
      for the highway primitives or ``("torque",)`` for a pendulum. Every declaring part
      of a composition must give the same tuple (else :class:`CompositionError`);
      parts that never read ``u`` leave it ``None``. :class:`mpcbuilder.OCP` refuses a
      model with a part that reads ``u`` without declaring it (checked once per
      structure by tracing the part), so a primitive written for ``(a, delta)`` cannot be
      composed with a one-input model by accident.
    * ``input_bounds``: optionally ``(u_min, u_max)``, the box the model's actuators allow
      (the :class:`~mpcbuilder.primitives.KinematicBicycle` declares highway-env's
      ``±5 m/s²`` and ``±π/4 rad``). An OCP without explicit bounds uses the intersection
      of the declared boxes, and refuses to be built when no part declares any.

    Example:
      >>> from mpcbuilder._pytree import pytree_dataclass, static
      >>> @pytree_dataclass
      ... class Pendulum(Primitive):
      ...     name: str = static("pendulum")
      ...     input_names = ("torque",)
      ...     input_bounds = ((-2.0,), (2.0,))
      ...     def state_spec(self):
      ...         return {"phi": (), "omega": ()}
      ...     def dynamics(self, x, u):
      ...         return {"phi": x["omega"], "omega": -9.81 * jnp.sin(x["phi"]) + u[0]}
      >>> from mpcbuilder import OCP
      >>> OCP(Pendulum()).n_u
      1
    """

    #: Names of the inputs the primitive is written for (one per entry of ``u``), or None
    #: if it never reads ``u``. See the class docstring.
    input_names: ClassVar[tuple[str, ...] | None] = None
    #: ``(u_min, u_max)`` the model's actuators allow, one value per input, or None.
    input_bounds: ClassVar[tuple[tuple[float, ...], tuple[float, ...]] | None] = None

    # ----- structure (static) -------------------------------------------------------
    def state_spec(self) -> dict[str, Shape]:
        """The state names this primitive owns (and integrates), with their shapes."""
        return {}

    def required_states(self) -> dict[str, Shape]:
        """State names this primitive reads but does not own, with their shapes."""
        return {}

    def inequality_names(self) -> tuple[str, ...]:
        """One label per entry of :meth:`inequality` (used in feasibility reports)."""
        return ()

    def equality_names(self) -> tuple[str, ...]:
        """One label per entry of :meth:`equality`."""
        return ()

    def parts(self) -> tuple[Primitive, ...]:
        """The leaf primitives this one is made of (itself, unless composite)."""
        return (self,)

    # ----- numbers (traced) ---------------------------------------------------------
    def initial_state(self) -> dict[str, Array]:
        """Measured initial values of owned states that the primitive carries itself.

        A surrounding vehicle knows where it is now; the ego model does not (its state
        comes from the caller). States not returned here must be given to the OCP.
        """
        return {}

    def initial_state_from(self, x0: Mapping[str, Array]) -> dict[str, Array]:
        """``x(t)`` of the owned states: from ``x0`` if given there, else the primitive's own.

        Raises:
          KeyError: if an owned state is neither in ``x0`` nor carried by the primitive.
        """
        own = self.initial_state()
        out = {}
        for name in self.state_spec():
            if name in x0:
                out[name] = x0[name]
            elif name in own:
                out[name] = own[name]
            else:
                raise MissingStateError(_missing_message(name, self.name, x0))
        return out

    def dynamics(self, x: State, u: Array) -> dict[str, Array]:
        """Continuous-time derivatives of the owned states (integrated with Euler, eq. 5)."""
        return {}

    def cost(self, s: Stage) -> Array:
        """Stage cost ``J_k``."""
        return jnp.zeros((), DTYPE)

    def inequality(self, s: Stage) -> Array:
        """Inequality constraints ``g_k``; feasible where every entry is ``<= 0``."""
        return jnp.zeros((0,), DTYPE)

    def equality(self, s: Stage) -> Array:
        """Equality constraints ``h_k``; feasible where every entry is ``== 0``."""
        return jnp.zeros((0,), DTYPE)

    def constraint_groups(self, s: Stage) -> list[tuple[Array, Array]]:
        """``(g, h)`` per leaf primitive. Penalties sum over groups instead of over one
        concatenated vector: the same numbers, without materialising the concatenation
        for every sample (which XLA:CPU fuses badly)."""
        return [(self.inequality(s), self.equality(s))]

    # ----- algebra --------------------------------------------------------------------
    def __add__(self, other: Primitive) -> Composite:
        """``p + q`` is the paper's ``p ⊕ q``; it only calls :func:`compose`."""
        if not isinstance(other, Primitive):
            return NotImplemented
        return compose(self, other)

    # ----- conveniences -----------------------------------------------------------------
    @property
    def n_g(self) -> int:
        return len(self.inequality_names())

    @property
    def n_h(self) -> int:
        return len(self.equality_names())

    def state_dim(self) -> int:
        """Total number of scalar state entries owned (``dim X``)."""
        size = 0
        for shape in self.state_spec().values():
            n = 1
            for d in shape:
                n *= d
            size += n
        return size


@pytree_dataclass
class Empty(Primitive):
    """The empty primitive: no state, zero cost, no constraints; the identity of ⊕."""

    name: str = static("empty")


class CompositionError(ValueError):
    """Raised when primitives cannot be composed (state or input conflicts)."""


@pytree_dataclass
class Composite(Primitive):
    """The ⊕-composition of primitives. Build it with :func:`compose` or ``p + q``."""

    members: tuple[Primitive, ...] = ()

    def __post_init__(self) -> None:
        _check(self.members)

    @property
    def name(self) -> str:
        return "+".join(p.name for p in self.members) or "empty"

    @property
    def input_names(self) -> tuple[str, ...] | None:  # type: ignore[override]
        for p in self.members:
            if p.input_names is not None:
                return p.input_names
        return None

    @property
    def input_bounds(self):  # type: ignore[override]
        """The intersection of the boxes the members declare (None if none declares one)."""
        boxes = [p.input_bounds for p in self.members if p.input_bounds is not None]
        if not boxes:
            return None
        if len(boxes) == 1:
            return boxes[0]
        lo = tuple(max(vals) for vals in zip(*(b[0] for b in boxes), strict=True))
        hi = tuple(min(vals) for vals in zip(*(b[1] for b in boxes), strict=True))
        return lo, hi

    def parts(self) -> tuple[Primitive, ...]:
        return self.members

    def state_spec(self) -> dict[str, Shape]:
        spec: dict[str, Shape] = {}
        for p in self.members:
            spec.update(p.state_spec())
        return spec

    def required_states(self) -> dict[str, Shape]:
        owned = self.state_spec()
        req: dict[str, Shape] = {}
        for p in self.members:
            for k, v in p.required_states().items():
                if k not in owned:
                    req[k] = v
        return req

    def inequality_names(self) -> tuple[str, ...]:
        return tuple(f"{p.name}/{n}" for p in self.members for n in p.inequality_names())

    def equality_names(self) -> tuple[str, ...]:
        return tuple(f"{p.name}/{n}" for p in self.members for n in p.equality_names())

    def initial_state(self) -> dict[str, Array]:
        out: dict[str, Array] = {}
        for p in self.members:
            out.update(p.initial_state())
        return out

    def initial_state_from(self, x0) -> dict[str, Array]:
        out: dict[str, Array] = {}
        for p in self.members:  # per member, so a missing state names its owner
            out.update(p.initial_state_from(x0))
        return out

    def dynamics(self, x: State, u: Array) -> dict[str, Array]:
        out: dict[str, Array] = {}
        for p in self.members:
            out.update(p.dynamics(x, u))
        return out

    def cost(self, s: Stage) -> Array:
        total = jnp.zeros((), DTYPE)
        for p in self.members:
            total = total + p.cost(s)
        return total

    def inequality(self, s: Stage) -> Array:
        return _concat([p.inequality(s) for p in self.members])

    def equality(self, s: Stage) -> Array:
        return _concat([p.equality(s) for p in self.members])

    def constraint_groups(self, s: Stage) -> list[tuple[Array, Array]]:
        return [grp for p in self.members for grp in p.constraint_groups(s)]


def _concat(vs: list[Array]) -> Array:
    vs = [jnp.reshape(v, (-1,)) for v in vs]
    if not vs:
        return jnp.zeros((0,), DTYPE)
    return jnp.concatenate(vs)


def compose(*primitives: Primitive) -> Composite:
    """Compose primitives with ⊕ (paper eq. 7). ``p + q`` calls this.

    Args:
      *primitives: the primitives, in order; their constraint vectors are concatenated in
        this order.

    Returns:
      A :class:`Composite` primitive.

    Raises:
      CompositionError: two parts own the same state name, a state is read with a shape
        different from the one it is owned with, or the parts disagree on the input space.

    Example:
      >>> from mpcbuilder.primitives import KinematicBicycle, LaneKeep
      >>> ocp_model = compose(KinematicBicycle(), LaneKeep(y_ref=0.0))
      >>> sorted(ocp_model.state_spec())
      ['theta', 'v', 'x', 'y']
    """
    flat: list[Primitive] = []
    for p in primitives:
        if not isinstance(p, Primitive):
            raise CompositionError(f"compose() takes primitives, got {type(p).__name__}")
        for q in p.parts():
            if not isinstance(q, Empty):
                flat.append(q)
    return Composite(tuple(flat))


def _check(members: tuple[Primitive, ...]) -> None:
    if not all(isinstance(m, Primitive) for m in members):
        return  # unflatten placeholders during tree transformations
    owner: dict[str, tuple[str, Shape]] = {}
    for p in members:
        for name, shape in p.state_spec().items():
            if name in owner:
                prev, prev_shape = owner[name]
                detail = (
                    f"shapes {prev_shape} and {shape}" if prev_shape != shape else f"shape {shape}"
                )
                raise CompositionError(
                    f"state {name!r} is claimed by both {prev!r} and {p.name!r} ({detail}); "
                    "each state must have exactly one owner"
                )
            owner[name] = (p.name, tuple(shape))
    for p in members:
        for name, shape in p.required_states().items():
            if name in owner and owner[name][1] != tuple(shape):
                raise CompositionError(
                    f"{p.name!r} reads state {name!r} with shape {tuple(shape)}, but "
                    f"{owner[name][0]!r} owns it with shape {owner[name][1]}"
                )
    inputs = {p.name: p.input_names for p in members if p.input_names is not None}
    if len(set(inputs.values())) > 1:
        raise CompositionError(f"primitives disagree on the input space: {inputs}")
    for p in members:
        box = p.input_bounds
        if box is None:
            continue
        names = p.input_names
        n_u = len(names) if names is not None else None
        if len(box) != 2 or (n_u is not None and any(len(b) != n_u for b in box)):
            raise CompositionError(
                f"{p.name!r}.input_bounds must be (u_min, u_max) with one value per input "
                f"of {names}, got {box!r}"
            )
