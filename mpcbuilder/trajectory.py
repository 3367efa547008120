"""What a rollout gives back, and the warm start of the next plan from the last one.

:class:`Trajectory` holds a rollout's states and per-stage ``J_k``, ``g_k``, ``h_k``;
:func:`shift` turns a plan into the next control step's initial guess, and
:func:`as_previous_inputs` a plan solved now into what the feasibility check takes.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from mpcbuilder.primitive import Array


class Trajectory(NamedTuple):
    """A rollout: states and per-stage values for ``k = 0..N`` (leading axis ``N + 1``)."""

    states: dict[str, Array]
    cost: Array  # (N + 1,) stage costs J_k
    g: Array  # (N + 1, n_g)
    h: Array  # (N + 1, n_h)

    @property
    def total_cost(self) -> Array:
        """``J_{0:N} = Σ_k J_k`` (eq. 3)."""
        return jnp.sum(self.cost)


def shift(us: Array) -> Array:
    """Warm start: drop the first input and repeat the last, ``û(k+1 | t-1)``."""
    return jnp.concatenate([us[1:], us[-1:]], axis=0)


def as_previous_inputs(us: Array) -> Array:
    """A plan ``û(· | t)`` solved at this step, in the form of ``û(· | t-1)``.

    :func:`~mpcbuilder.feasibility.check_feasibility` shifts the inputs it is given (they
    are the previous step's plan); to check a plan solved from the current state, its
    first input is put in front: ``shift(as_previous_inputs(us))`` is ``us`` with its last
    input replaced by the one before, and the check counts no step that input reaches.
    """
    return jnp.concatenate([us[:1], us[:-1]], axis=0)
