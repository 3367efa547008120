"""One of several primitives, chosen by a traced index: a task switch as a number.

⊕ fixes which primitives an OCP has, and that is structure: an OCP with ``LaneKeep`` and
one with ``LaneChange`` compile apart. That is right for one controller (each structure
compiles once), but a batch of problems that are in *different* tasks at the same step
(a vmap over episodes, say) needs one structure for all of them. :class:`OneOf` holds every
option in its structure and picks the active one with a traced ``index``: changing the
task is then a change of numbers, which never recompiles and vmaps.

What the chosen option contributes is exactly what it contributes alone: its cost, its
constraints and its dynamics. The other options' constraints stay in the vector (its
length is structure) but are satisfied: ``-inf`` for inequalities and ``0`` for
equalities, so a penalty, the feasibility check and its ``excess`` see only the chosen
option's. Every option is evaluated and the chosen one selected (``jnp.where``): under a
vmap over samples or problems that is what a conditional becomes anyway, and the options
are small next to the rollout.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import numpy as np

from mpcbuilder._pytree import DTYPE, pytree_dataclass, static
from mpcbuilder.primitive import CompositionError, Primitive
from mpcbuilder.stage import Array, Shape, Stage, State

__all__ = ["OneOf"]


@pytree_dataclass
class OneOf(Primitive):
    """The option ``options[index]`` of several primitives, ``index`` traced.

    Attributes:
      options: the primitives to choose from (structure). They must own the same states
        (most own none: costs and constraints on the model's states) and agree on the
        input space.
      index: which option is active, an integer (traced: a new index never recompiles).
        Out of range, no option is active (zero cost, every constraint satisfied).
      name: the label of its constraints (``"<name>/<option>/<constraint>"``).

    Example (a lane to keep, or a lane to change to, as one structure):
      >>> from mpcbuilder import OCP
      >>> from mpcbuilder.primitives import KinematicBicycle, LaneChange, LaneKeep
      >>> lateral = OneOf((LaneKeep(y_ref=0.0), LaneChange(y_ref=4.0)), index=0, name="lat")
      >>> ocp = OCP(KinematicBicycle() + lateral, horizon=5)
      >>> ocp.inequality_names()[0]  # both options' constraints, the inactive satisfied
      'lat/lane_keep/y_min'
      >>> import dataclasses
      >>> other = OCP(KinematicBicycle() + dataclasses.replace(lateral, index=1), horizon=5)
      >>> import jax
      >>> jax.tree.structure(ocp) == jax.tree.structure(other)  # one compiled step for both
      True
    """

    options: tuple[Primitive, ...] = ()
    index: Array = 0
    name: str = static("one_of")

    def __post_init__(self) -> None:
        if not isinstance(self.options, tuple) or not all(
            isinstance(o, Primitive) for o in self.options
        ):
            return  # unflatten placeholders during tree transformations
        if not self.options:
            raise CompositionError("OneOf needs at least one option")
        specs = [o.state_spec() for o in self.options]
        if any(spec != specs[0] for spec in specs[1:]):
            raise CompositionError(
                f"OneOf {self.name!r}: the options must own the same states, got "
                + ", ".join(
                    f"{o.name}: {sorted(s)}" for o, s in zip(self.options, specs, strict=True)
                )
            )
        declared = {o.input_names for o in self.options if o.input_names is not None}
        if len(declared) > 1:
            raise CompositionError(
                f"OneOf {self.name!r}: the options disagree on the inputs: {sorted(declared)}"
            )
        index = self.index
        if isinstance(index, (bool, float)) or (
            isinstance(index, np.ndarray) and not np.issubdtype(index.dtype, np.integer)
        ):
            raise TypeError(f"OneOf {self.name!r}: index must be an integer, got {index!r}")
        if isinstance(index, (int, np.integer, np.ndarray)):
            object.__setattr__(self, "index", np.asarray(index, np.int32))

    # ----- structure ----------------------------------------------------------------
    @property
    def input_names(self) -> tuple[str, ...] | None:  # type: ignore[override]
        for o in self.options:
            if o.input_names is not None:
                return o.input_names
        return None

    def state_spec(self) -> dict[str, Shape]:
        return dict(self.options[0].state_spec())

    def required_states(self) -> dict[str, Shape]:
        req: dict[str, Shape] = {}
        for o in self.options:
            req.update(o.required_states())
        return req

    def inequality_names(self) -> tuple[str, ...]:
        return tuple(f"{o.name}/{n}" for o in self.options for n in o.inequality_names())

    def equality_names(self) -> tuple[str, ...]:
        return tuple(f"{o.name}/{n}" for o in self.options for n in o.equality_names())

    # ----- numbers ------------------------------------------------------------------
    def _active(self, i: int) -> Array:
        return jnp.asarray(self.index) == i

    def _pick(self, values: list[Any]) -> Any:
        """The active option's value (zeros when none is); values share one shape."""
        out = jnp.zeros_like(values[0])
        for i, v in enumerate(values):
            out = jnp.where(self._active(i), v, out)
        return out

    def initial_state(self) -> dict[str, Array]:
        own = [o.initial_state() for o in self.options]
        names = set.intersection(*(set(d) for d in own))
        return {k: self._pick([d[k] for d in own]) for k in sorted(names)}

    def dynamics(self, x: State, u: Array) -> dict[str, Array]:
        rates = [o.dynamics(x, u) for o in self.options]
        return {k: self._pick([r[k] for r in rates]) for k in rates[0]}

    def cost(self, s: Stage) -> Array:
        return self._pick([jnp.asarray(o.cost(s), DTYPE) for o in self.options])

    def _off_g(self, i: int, g: Array) -> Array:
        """Option ``i``'s inequalities, satisfied (``-inf``) unless it is active."""
        return jnp.where(self._active(i), jnp.reshape(g, (-1,)), -jnp.inf)

    def _off_h(self, i: int, h: Array) -> Array:
        """Option ``i``'s equalities, satisfied (``0``) unless it is active."""
        return jnp.where(self._active(i), jnp.reshape(h, (-1,)), 0.0)

    def constraint_groups(self, s: Stage) -> list[tuple[Array, Array]]:
        return [
            (self._off_g(i, g), self._off_h(i, h))
            for i, o in enumerate(self.options)
            for g, h in o.constraint_groups(s)
        ]

    def inequality(self, s: Stage) -> Array:
        parts = [self._off_g(i, o.inequality(s)) for i, o in enumerate(self.options)]
        return jnp.concatenate(parts)

    def equality(self, s: Stage) -> Array:
        parts = [self._off_h(i, o.equality(s)) for i, o in enumerate(self.options)]
        return jnp.concatenate(parts)
