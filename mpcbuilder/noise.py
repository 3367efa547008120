"""MPPI's Gaussian perturbations from a counter-based Threefry-2x32 stream, unrolled.

Why not ``jax.random.normal``: on the CPU backend JAX lowers its Threefry hash with the
20 rounds *rolled* into a ``while`` loop (to keep compile times down), and XLA then runs
every round group as separate small kernels. For MPPI's ``N · n_u · K`` draws that loop
took 4.1 ms of a ~16 ms control step at K = 16384 on the 2-core CI machine class. The same
hash written out round by round fuses into a few elementwise kernels and took 1.9 ms
(0.46 → 0.26 ms at K = 1024, 1.5 → 0.5 ms at K = 4096; ``jax.jit`` of
``jax.random.normal`` against :func:`normal` on ``(20, 2, K)``, after a split each). The
statistics are those of Threefry-2x32-20
(Salmon et al., "Parallel random numbers: as easy as 1, 2, 3", SC 2011), which is also
what JAX's default PRNG is.

The streams are *not* bit-identical to ``jax.random``'s (the counter layout and the
uniform-to-normal map are this module's own); they are deterministic functions of the
key, and keys are ordinary typed JAX keys (``jax.random.key(seed)``) of the default
``threefry2x32`` implementation, or legacy raw ``jax.random.PRNGKey(seed)`` words. Another
key implementation raises a ``TypeError`` rather than silently drawing from a different
generator.

Example:
  >>> import jax
  >>> key, sub = split(jax.random.key(0))
  >>> normal(sub, (3, 4)).shape
  (3, 4)
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from mpcbuilder._pytree import DTYPE
from mpcbuilder.primitive import Array

_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_PARITY = np.uint32(0x1BD11BDA)  # Threefish's key-schedule constant
_EXPONENT_ONE = np.uint32(0x3F800000)  # float32 1.0: 23 random mantissa bits give [1, 2)


def _rotl(x: Array, r: int) -> Array:
    return (x << np.uint32(r)) | (x >> np.uint32(32 - r))


def threefry2x32(key: Array, x0: Array, x1: Array) -> tuple[Array, Array]:
    """The Threefry-2x32 hash with 20 rounds of two ``uint32`` counter words.

    Args:
      key: the two ``uint32`` key words, shape ``(2,)``.
      x0, x1: counter words, ``uint32`` arrays of one shape.

    Returns:
      The two hashed words, each shaped like ``x0``.
    """
    k = (key[0], key[1], key[0] ^ key[1] ^ _PARITY)
    x0, x1 = x0 + k[0], x1 + k[1]
    # Five groups of four rounds; after each group inject the rotated key schedule.
    for group in range(5):
        for r in _ROTATIONS[group % 2]:
            x0 = x0 + x1
            x1 = _rotl(x1, r) ^ x0
        x0 = x0 + k[(group + 1) % 3]
        x1 = x1 + k[(group + 2) % 3] + np.uint32(group + 1)
    return x0, x1


def _is_typed(key: Array) -> bool:
    return jnp.issubdtype(key.dtype, jax.dtypes.prng_key)


def _key_words(key: Array) -> Array:
    if not _is_typed(key):  # a legacy raw key, jax.random.PRNGKey(seed): two uint32 words
        if key.shape != (2,) or key.dtype != jnp.uint32:
            raise TypeError(
                f"expected a PRNG key (jax.random.key(seed)), got an array of shape "
                f"{key.shape} and dtype {key.dtype}"
            )
        return key
    impl = str(jax.random.key_impl(key))
    if "threefry" not in impl:
        raise TypeError(
            f"mpcbuilder.noise draws from a Threefry-2x32 stream and needs a threefry2x32 "
            f"key (jax.random.key(seed)); got a key of implementation {impl!r}"
        )
    return jax.random.key_data(key)


def split(key: Array) -> tuple[Array, Array]:
    """Two new keys from ``key``: ``(next key, key for this step's draws)``, of its kind
    (typed keys give typed keys, legacy raw ``uint32`` keys give raw keys)."""
    words = _key_words(key)
    zero = jnp.zeros((2,), jnp.uint32)
    y0, y1 = threefry2x32(words, zero, jnp.arange(2, dtype=jnp.uint32))
    a, b = jnp.stack([y0[0], y1[0]]), jnp.stack([y0[1], y1[1]])
    if not _is_typed(key):
        return a, b
    impl = jax.random.key_impl(key)
    return jax.random.wrap_key_data(a, impl=impl), jax.random.wrap_key_data(b, impl=impl)


def uniform_bits(key: Array, size: int) -> Array:
    """``size`` random ``uint32`` words: the hash of counters ``0 .. ceil(size / 2) - 1``."""
    words = _key_words(key)
    half = (size + 1) // 2
    counter = jnp.arange(half, dtype=jnp.uint32)
    y0, y1 = threefry2x32(words, counter, jnp.full((half,), np.uint32(half), jnp.uint32))
    return jnp.concatenate([y0, y1])[:size]


def normal(key: Array, shape: tuple[int, ...], dtype=DTYPE) -> Array:
    """Standard normal draws of ``shape``: ``√2 · erfinv(u)`` with ``u`` uniform on (-1, 1).

    ``u`` takes the 23 top bits of each word as a float in [1, 2), mapped to [-1, 1) and
    nudged off -1 (where ``erfinv`` is infinite): the smallest draw is about -5.4.
    """
    size = math.prod(shape)
    bits = uniform_bits(key, size)
    unit = jax.lax.bitcast_convert_type((bits >> np.uint32(9)) | _EXPONENT_ONE, jnp.float32)
    u = jnp.maximum(2.0 * unit - 3.0, np.float32(-1.0) + np.float32(2.0**-24))
    z = np.float32(math.sqrt(2.0)) * jax.lax.erf_inv(u)
    return jnp.reshape(z, shape).astype(dtype)
