"""The distance between the ego's body and every other car's, on :class:`~.observe.Perceived`
arrays.

The pure-JAX twin of the host's :mod:`mpcbuilder.driving.envs.clearance` (its module
docstring has the definitions: heading-rotated 5 m x 2 m bodies bounded by axis-aligned
boxes, the distance between the boxes, the smallest time-to-collision of a car in the
ego's path), with the ``valid`` mask in place of a varying row count, so that it jits and
vmaps over a batch of scenes. The numbers keep the :class:`~.observe.Perceived`'s dtype.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp

from mpcbuilder.driving.batched.observe import Perceived
from mpcbuilder.driving.envs.clearance import clearance_arrays

__all__ = ["body_clearance"]

Array = Any


def body_clearance(p: Perceived) -> Array:
    """``(distance, ttc)``: the smallest clearance to any perceived car [m] and the smallest
    time-to-collision of a car in the ego's path [s] (the host's ``body_clearance``).

    ``inf`` for both without a perceived car.

    Example:
      >>> p = Perceived(ego=jnp.array([0.0, 4.0, 0.0, 25.0]),
      ...               vehicles=jnp.array([[12.0, 4.0, 20.0, 0.0], [3.0, 7.5, 25.0, 0.0],
      ...                                   [1.0, 4.0, 0.0, 0.0]]),
      ...               valid=jnp.array([True, True, False]),  # the third row is not a car
      ...               lane_centers=jnp.array([0.0, 4.0, 8.0]))
      >>> body_clearance(p).tolist()
      [1.5, 1.399999976158142]
    """
    return clearance_arrays(p.ego, p.vehicles, p.valid, jnp)
