"""The composition operator ⊕ (paper eq. 6-7): one canonical function, ``compose``.

``compose(p1, ..., pM)`` is the primitive with X = X_1 × ... × X_M, f = f_1 × ... × f_M,
J = Σ J_i, and g, h the concatenation of the parts' constraints, in order. Nested
compositions are flattened and empty primitives dropped, so ⊕ is associative and has the
empty primitive as identity *structurally*, not only numerically.
"""

from __future__ import annotations

import jax.numpy as jnp

from mpcbuilder._pytree import DTYPE, pytree_dataclass
from mpcbuilder.primitive import Array, Empty, Primitive, Shape, Stage, State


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
