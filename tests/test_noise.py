"""mpcbuilder.noise: the unrolled Threefry hash and the Gaussian draws built on it."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.extend.random import threefry_2x32

from mpcbuilder import noise


def _u32(rng, n):
    return jnp.asarray(rng.integers(0, 2**32, n, dtype=np.uint64).astype(np.uint32))


def test_threefry_known_answer():
    # Random123's known-answer vector for Threefry-2x32-20, key 0 and counter 0.
    zero = jnp.zeros((1,), jnp.uint32)
    y0, y1 = noise.threefry2x32(jnp.zeros((2,), jnp.uint32), zero, zero)
    assert (int(y0[0]), int(y1[0])) == (0x6B200159, 0x99BA4EFE)


def test_threefry_equals_jax_hash_bit_for_bit():
    rng = np.random.default_rng(0)
    for _ in range(3):
        key, count = _u32(rng, 2), _u32(rng, 2 * 257)
        y0, y1 = jax.jit(noise.threefry2x32)(key, count[:257], count[257:])
        np.testing.assert_array_equal(np.concatenate([y0, y1]), threefry_2x32(key, count))


def test_normal_statistics():
    z = np.asarray(jax.jit(lambda k: noise.normal(k, (20, 2, 4096)))(jax.random.key(3))).ravel()
    n = z.size
    assert abs(z.mean()) < 4 / math.sqrt(n) and abs(z.std() - 1.0) < 4 / math.sqrt(2 * n)
    # Tail mass and a Kolmogorov-Smirnov distance against the normal CDF.
    assert abs(np.mean(np.abs(z) > 2.0) - 0.0455) < 0.004
    s = np.sort(z)
    cdf = 0.5 * (1.0 + np.vectorize(math.erf)(s / math.sqrt(2.0)))
    assert np.max(np.abs(cdf - np.arange(1, n + 1) / n)) < 1.63 / math.sqrt(n)  # 1 % level
    assert np.all(np.isfinite(z)) and z.dtype == np.float32


def test_extreme_words_stay_finite():
    # The all-zero and all-one words are the ends of the uniform map (erfinv(±1) = ±inf).
    bits = jnp.asarray([0, 2**32 - 1], jnp.uint32)
    unit = jax.lax.bitcast_convert_type((bits >> 9) | noise._EXPONENT_ONE, jnp.float32)
    u = jnp.maximum(2.0 * unit - 3.0, -1.0 + 2.0**-24)
    z = np.sqrt(2.0) * np.asarray(jax.lax.erf_inv(u))
    assert np.all(np.isfinite(z)) and z[0] < -5.0 and z[1] > 5.0


def test_split_is_deterministic_and_streams_differ():
    key = jax.random.key(11)
    (a, b), (c, d) = noise.split(key), noise.split(key)
    words = [np.asarray(jax.random.key_data(k)) for k in (key, a, b)]
    np.testing.assert_array_equal(jax.random.key_data(a), jax.random.key_data(c))
    np.testing.assert_array_equal(jax.random.key_data(b), jax.random.key_data(d))
    assert len({w.tobytes() for w in words}) == 3
    za, zb = noise.normal(a, (1000,)), noise.normal(b, (1000,))
    assert abs(np.corrcoef(za, zb)[0, 1]) < 0.15


def test_odd_sizes_and_shapes():
    z = noise.normal(jax.random.key(0), (3, 5, 7))
    assert z.shape == (3, 5, 7)
    bits = np.asarray(noise.uniform_bits(jax.random.key(0), 7))
    assert bits.shape == (7,) and bits.dtype == np.uint32 and len(set(bits.tolist())) == 7


def test_other_key_implementations_are_refused():
    with pytest.raises(TypeError, match="threefry2x32"):
        noise.normal(jax.random.key(0, impl="rbg"), (4,))


def test_legacy_raw_keys_work_like_typed_ones():
    typed, raw = jax.random.key(5), jax.random.PRNGKey(5)
    (ta, tb), (ra, rb) = noise.split(typed), noise.split(raw)
    np.testing.assert_array_equal(jax.random.key_data(ta), ra)
    np.testing.assert_array_equal(noise.normal(tb, (8,)), noise.normal(rb, (8,)))
    with pytest.raises(TypeError, match="PRNG key"):
        noise.normal(jnp.zeros((3,), jnp.uint32), (4,))
