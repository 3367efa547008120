"""mpcbuilder.trig.sincos: the error its docstring states, and the bicycle's opt-in use of it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpcbuilder import OCP
from mpcbuilder.primitives import ConstantSpeed, KinematicBicycle, LaneKeep
from mpcbuilder.trig import sincos


def _errors(lo: float, hi: float, n: int = 1_000_001):
    """Max absolute error and max error in ulps of (sin, cos) on a float32 grid."""
    xs = np.linspace(lo, hi, n).astype(np.float32)
    s, c = jax.jit(sincos)(jnp.asarray(xs))
    x64 = xs.astype(np.float64)
    out = []
    for got, ref in ((s, np.sin(x64)), (c, np.cos(x64))):
        err = np.abs(np.asarray(got, np.float64) - ref)
        ulp = np.spacing(np.maximum(np.abs(ref), 2.0**-126).astype(np.float32)).astype(np.float64)
        out.append((err.max(), (err / ulp).max()))
    return out


def test_within_1_6_ulp_on_vehicle_angles():
    for max_abs, max_ulp in _errors(-4.0, 4.0):
        assert max_abs <= 1e-7
        assert max_ulp <= 1.6


def test_within_1e_7_absolute_up_to_1e5_rad():
    for max_abs, _ in _errors(-1e5, 1e5):
        assert max_abs <= 1e-7


def test_special_points_and_dtype():
    x = jnp.asarray([0.0, -0.0, np.pi / 2, np.pi, -np.pi / 2, 1e-30], jnp.float32)
    s, c = sincos(x)
    assert s.dtype == c.dtype == jnp.float32
    np.testing.assert_allclose(s, np.sin(np.asarray(x, np.float64)), atol=1e-7)
    np.testing.assert_allclose(c, np.cos(np.asarray(x, np.float64)), atol=1e-7)


def test_polynomial_bicycle_rolls_out_like_the_default_one():
    x0 = {"x": 0.0, "y": 0.5, "theta": 0.3, "v": 25.0}
    us = jnp.stack([jnp.linspace(-3, 3, 20), jnp.linspace(-0.6, 0.6, 20)], axis=1)
    trajs = [
        OCP(KinematicBicycle(trig=trig) + LaneKeep() + ConstantSpeed()).rollout(x0, us)
        for trig in ("xla", "polynomial")
    ]
    for name in ("x", "y", "theta", "v"):
        np.testing.assert_allclose(trajs[0].states[name], trajs[1].states[name], atol=2e-5)
    np.testing.assert_allclose(trajs[0].cost, trajs[1].cost, rtol=1e-5)


def test_bicycle_rejects_an_unknown_trig():
    with pytest.raises(ValueError, match="trig must be"):
        KinematicBicycle(trig="fast")
