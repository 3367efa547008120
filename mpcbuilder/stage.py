"""What a primitive sees at one horizon step (:class:`Stage`), and the types around it.

Also the house input space of the highway primitives, ``u = (a, delta)``, and its
actuator box; the core reads :data:`INPUTS` only to pick the solvers' tuned defaults
for that input space (:func:`mpcbuilder.solvers.checks.per_input_default`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import jax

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
