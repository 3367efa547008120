"""Sine and cosine from one range reduction and two short polynomials, vectorisable.

Why: XLA:CPU's ``sin`` and ``cos`` are accurate to half an ulp but slow: ``jnp.sin(x) +
jnp.cos(x)`` on 65 536 float32 angles took about 600 µs on the 2-core CI machine class,
and :func:`sincos` 41 µs (``jax.jit`` of each, pinned to one core). In a kinematic
bicycle rollout the four trigonometric calls per sample and step were about a quarter
of the MPPI step (``jax.profiler`` trace at K = 4096). :func:`sincos` is opt-in
(``KinematicBicycle(trig="polynomial")``) because it is less accurate than XLA's functions:

* method: ``x = k·π/2 + r`` with ``k = round(2x/π)`` and a three-part Cody-Waite
  split of π/2 (Cephes' ``DP1..DP3``), then Cephes' ``sinf``/``cosf`` minimax
  polynomials on ``|r| <= π/4`` and the quadrant of ``k``;
* error (``tests/test_trig.py``, against float64 NumPy on a dense grid): at most
  1.6 ulp of the result for ``|x| <= 4`` rad, and at most 1e-7 absolute for
  ``|x| <= 1e5`` rad (XLA's functions: about 3.3e-8); beyond that the reduction loses
  accuracy. Steering angles and headings of a vehicle MPC stay far inside.
"""

from __future__ import annotations

from typing import Literal

import jax.numpy as jnp
import numpy as np

from mpcbuilder.primitive import Array

#: How a model may compute sin/cos: XLA's functions, or :func:`sincos`.
Method = Literal["xla", "polynomial"]
METHODS: tuple[str, ...] = ("xla", "polynomial")

_F = np.float32
_TWO_OVER_PI = _F(2.0 / np.pi)
# π/2 = _PIO2_1 + _PIO2_2 + _PIO2_3, the first two with few mantissa bits so that k·part
# is exact for the k this range reduction meets (Cephes' DP1..DP3, doubled).
_PIO2_1 = _F(1.5703125)
_PIO2_2 = _F(4.837512969970703125e-4)
_PIO2_3 = _F(7.54978995489188216e-8)
_SIN = (_F(-1.6666654611e-1), _F(8.3321608736e-3), _F(-1.9515295891e-4))
_COS = (_F(4.166664568298827e-2), _F(-1.388731625493765e-3), _F(2.443315711809948e-5))


def sincos(x: Array) -> tuple[Array, Array]:
    """``(sin x, cos x)`` of a float32 array (see the module docstring for the error)."""
    x = jnp.asarray(x, jnp.float32)
    k = jnp.round(x * _TWO_OVER_PI)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    z = r * r
    s = r + r * z * (_SIN[0] + z * (_SIN[1] + z * _SIN[2]))
    c = _F(1.0) - _F(0.5) * z + z * z * (_COS[0] + z * (_COS[1] + z * _COS[2]))
    q = k.astype(jnp.int32)
    odd = (q & 1) == 1
    sin = jnp.where(odd, c, s)
    cos = jnp.where(odd, s, c)
    sin = jnp.where((q & 2) == 2, -sin, sin)
    cos = jnp.where(((q + 1) & 2) == 2, -cos, cos)
    return sin, cos


def sin_cos(x: Array, method: Method = "xla") -> tuple[Array, Array]:
    """``(sin x, cos x)`` by ``method``: ``"xla"`` (``jnp.sin``/``jnp.cos``) or
    ``"polynomial"`` (:func:`sincos`). ``method`` is structure (a Python string)."""
    if method == "polynomial":
        return sincos(x)
    return jnp.sin(x), jnp.cos(x)
