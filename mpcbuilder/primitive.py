"""The MPC primitive P = (X, f, J, g, h) of the paper (eq. 8) and what it sees per step.

A primitive owns a (possibly empty) slice of the state, gives the dynamics of that slice
under the shared input ``u`` (the highway primitives' ``u = (a, delta)``), and contributes
a stage cost ``J``, inequality constraints ``g <= 0`` and equality constraints ``h == 0``.
Every function is evaluated per horizon step ``k`` on a :class:`Stage`, which gives access
to the whole composite state, the input ``u_k``, the previous input ``u_{k-1}`` (for the
rate terms of Table I) and the composite state derivative ``f(x_k, u_k)`` (for
``theta_dot``).

Concrete primitives are frozen pytree dataclasses (see :mod:`mpcbuilder._pytree`): numbers
are leaves, names and dimensions are static.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from mpcbuilder._pytree import DTYPE, pytree_dataclass, static

if TYPE_CHECKING:  # pragma: no cover
    from mpcbuilder.compose import Composite

Array = jax.Array
State = Mapping[str, Array]
Shape = tuple[int, ...]

#: Index of the acceleration and of the steering angle in the shared input ``u``.
A, DELTA = 0, 1
#: The shared input space of the highway primitives (house convention ``u = (a, delta)``).
INPUTS = ("a", "delta")
#: highway-env's actuator box for ``(a, delta)``: ±5 m/s² and ±π/4 rad. Declared by
#: :class:`~mpcbuilder.primitives.KinematicBicycle` (``input_bounds``), not a default of
#: :class:`~mpcbuilder.OCP`.
U_MIN = (-5.0, -math.pi / 4)
U_MAX = (5.0, math.pi / 4)


class Stage(NamedTuple):
    """Everything a primitive may read at horizon step ``k``.

    Attributes:
      x: the composite state at step k, one array per state name.
      u: the input ``u_k``, shape ``(n_u,)``.
      u_prev: the input ``u_{k-1}``, shape ``(n_u,)``; at ``k = 0`` the input applied last.
      dx: the composite state derivative ``f(x_k, u_k)``, one array per state name.
      t: time since the start of the horizon, ``k * dt``.
      dt: the discretisation step ``Delta tau``.
      terminal: True at the terminal stage ``k = N``. A Python bool inside an OCP's rollout,
        but a traced one when a Stage is passed through ``jit``: use ``jnp.where``.
    """

    x: State
    u: Array
    u_prev: Array
    dx: State
    t: Array
    dt: Array
    terminal: bool = False

    def rate(self) -> Array:
        """The input rate ``(u_k - u_{k-1}) / dt`` (Table I's ``a_dot``, ``delta_dot``)."""
        return (self.u - self.u_prev) / self.dt


class MissingStateError(KeyError, ValueError):
    """An initial state is neither in ``x0`` nor carried by its primitive.

    A ``KeyError`` (what it always was) and a ``ValueError`` (what every other refusal of
    a bad ``x0`` is)."""

    def __str__(self) -> str:  # KeyError would print the message's repr
        return str(self.args[0]) if self.args else ""


def _missing_message(name: str, owner: str, x0: Mapping[str, Any]) -> str:
    import difflib

    base = name.rsplit("/", 1)[-1]
    given = sorted(str(k) for k in x0)
    msg = f"initial state {name!r} of {owner!r} missing: give it in x0 (x0 has {given}"
    close = difflib.get_close_matches(base, given, n=1)
    return msg + (f"; did you mean {close[0]!r}?)" if close else ")")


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
        """``p + q`` is the paper's ``p ⊕ q``; it only calls :func:`mpcbuilder.compose`."""
        from mpcbuilder.compose import compose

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
