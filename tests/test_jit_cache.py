"""StructureCache: one compiled function per argument structure, LRU-bounded, counted."""

from __future__ import annotations

import logging

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpcbuilder import OCP
from mpcbuilder.jit_cache import PACK_MAX
from mpcbuilder.primitives import ConstantSpeed, KinematicBicycle, SurroundingVehicles
from mpcbuilder.runtime import StructureCache

pytestmark = pytest.mark.usefixtures("strict_ranks")


def total(tree):
    """A cheap pure function of any pytree of arrays."""
    return sum(jnp.sum(leaf) for leaf in jax.tree.leaves(tree))


# Three argument structures of the same function: a 1-, 2- and 3-tuple of arrays.
A = (jnp.ones(2),)
B = (jnp.ones(2), jnp.ones(2))
C = (jnp.ones(2), jnp.ones(2), jnp.ones(2))


def test_numbers_reuse_structures_compile_once():
    cache = StructureCache(total)
    assert cache.compilations == 0 and len(cache) == 0
    assert float(cache(A)) == 2.0
    assert float(cache((jnp.array([3.0, 3.0], jnp.float32),))) == 6.0  # new numbers
    assert cache.compilations == 1 and len(cache) == 1
    assert float(cache(B)) == 4.0
    assert cache.compilations == 2 and len(cache) == 2
    assert cache.get(A) is cache.get((jnp.zeros(2),))  # one compiled entry per structure
    assert cache.get(A) is not cache.get(B)


def test_lru_bound_and_eviction_count():
    cache = StructureCache(total, maxsize=2)
    cache(A)
    cache(B)
    cache(C)  # evicts A, the least recently used
    assert (len(cache), cache.evictions, cache.compilations) == (2, 1, 3)
    cache(C)
    cache(B)  # still cached
    assert cache.compilations == 3
    cache(A)  # evicted: compiles again, evicting C (B was used more recently)
    assert (len(cache), cache.evictions, cache.compilations) == (2, 2, 4)
    cache(B)
    assert cache.compilations == 4
    cache(C)
    assert (cache.evictions, cache.compilations) == (3, 5)


def test_use_refreshes_recency():
    cache = StructureCache(total, maxsize=2)
    cache(A)
    cache(B)
    cache(A)  # A is now the most recent: C evicts B
    cache(C)
    cache(A)
    assert cache.compilations == 3
    cache(B)
    assert cache.compilations == 4


def test_maxsize_must_be_positive():
    with pytest.raises(ValueError, match="maxsize must be >= 1"):
        StructureCache(total, maxsize=0)


def test_clear_forgets_compiled_structures():
    cache = StructureCache(total)
    cache(A)
    cache.clear()
    assert len(cache) == 0
    cache(A)
    assert cache.compilations == 2


def test_a_dtype_or_shape_change_is_counted_as_a_compilation():
    """A new abstract value (dtype, shape) is a new entry, compiled and counted."""
    cache = StructureCache(total)
    cache((jnp.ones(2),))
    cache((jnp.ones(2, jnp.int32),))
    cache((jnp.ones(3),))
    assert (len(cache), cache.compilations) == (3, 3)
    big = jnp.ones(PACK_MAX + 1)  # not packed: jit itself keys it, weak type included
    cache((big,))
    cache((jnp.full(PACK_MAX + 1, 1.0),))  # weakly typed: why primitives convert their numbers
    assert (len(cache), cache.compilations) == (4, 5)


def test_ocp_structure_is_the_key_and_numbers_are_not():
    def cost(ocp, x0, us):
        return ocp.total_cost(x0, us)

    cache = StructureCache(cost, maxsize=4, name="cost")
    x0 = {k: np.float32(v) for k, v in {"x": 0.0, "y": 0.0, "theta": 0.0, "v": 20.0}.items()}
    us = np.zeros((20, 2), np.float32)
    base = KinematicBicycle() + ConstantSpeed()
    for v_ref in (20, 25.0, np.float32(30.0)):
        cache(OCP(KinematicBicycle() + ConstantSpeed(v_ref=v_ref), dt=0.05), x0, us)
    assert cache.compilations == 1
    cache(OCP(base + SurroundingVehicles(n_slots=2)), x0, us)
    cache(OCP(base + SurroundingVehicles(n_slots=3)), x0, us)
    cache(OCP(base + SurroundingVehicles(n_slots=3, x=[5.0, 6.0, 7.0])), x0, us)
    assert cache.compilations == 3 and len(cache) == 3


def test_compilations_are_logged(caplog):
    cache = StructureCache(total, name="my_step")
    with caplog.at_level(logging.INFO, logger="mpcbuilder.jit_cache"):
        cache(A)
        cache(A)
    messages = [r.getMessage() for r in caplog.records]
    assert messages == ["my_step: compiling structure #1"]


def _mixed():
    """Small leaves of three dtypes and several shapes, host and device; a big one; a key."""
    return {
        "a": np.float32(1.5),
        "b": np.arange(6, dtype=np.float32).reshape(2, 3),
        "empty": np.zeros((0,), np.float32),
        "mask": np.array([True, False, True]),
        "i": np.array([3, 4], np.int32),
        "dev": jnp.full((2,), 2.0, jnp.float32),
        "big": np.ones(PACK_MAX + 1, np.float32),
        "key": jax.random.key(0),
    }


def _mixed_fn(t):
    bits = jax.random.bits(t["key"], (), jnp.uint32).astype(jnp.float32) * 0.0
    return (
        t["a"] * jnp.sum(t["b"], axis=0)
        + jnp.sum(t["mask"].astype(jnp.float32))
        + jnp.sum(t["i"]).astype(jnp.float32)
        + jnp.sum(t["empty"])
        + t["dev"][0]
        + t["big"][-1]
        + bits,
        t["b"].shape,
        t["mask"],
    )


def test_small_leaves_travel_packed_one_buffer_per_dtype_and_arrive_intact():
    cache = StructureCache(_mixed_fn)
    t = _mixed()
    out, shape, mask = cache(t)
    want, want_shape, want_mask = jax.jit(_mixed_fn)(t)
    np.testing.assert_array_equal(np.asarray(out), np.asarray(want))
    assert shape == want_shape == (2, 3)
    np.testing.assert_array_equal(np.asarray(mask), t["mask"])
    assert mask.dtype == jnp.bool_
    buffers, others = cache.get(t).arguments(t)
    on_cpu = jax.default_backend() == "cpu"  # small device arrays are packed on CPU only
    assert sorted(b.dtype.name for b in buffers) == ["bool", "float32", "int32"]
    assert sorted(b.size for b in buffers) == [2, 3, 9 if on_cpu else 7]
    assert len(others) == (2 if on_cpu else 3)  # the big array, the key (and "dev")
    # The compiled program takes those arrays, not one per leaf.
    assert len(jax.tree.leaves(cache.get(t).trace(t).args_info)) == 3 + len(others)


def test_new_numbers_reuse_the_entry_and_a_new_shape_compiles_once_more():
    cache = StructureCache(_mixed_fn)
    t = _mixed()
    cache(t)
    t2 = {**t, "a": np.float32(-2.0), "b": t["b"] * 3.0, "big": t["big"] * 2.0}
    out, _, _ = cache(t2)
    np.testing.assert_allclose(np.asarray(out), np.asarray(jax.jit(_mixed_fn)(t2)[0]))
    assert (cache.compilations, len(cache)) == (1, 1)
    cache({**t, "b": np.ones((3, 2), np.float32)})  # a new shape: a new entry
    assert (cache.compilations, len(cache)) == (2, 2)


@pytest.mark.skipif(
    jax.default_backend() != "cpu", reason="machine: device arrays are packed on CPU only"
)
def test_host_or_device_form_of_a_number_does_not_recompile_on_cpu():
    cache = StructureCache(_mixed_fn)
    t = _mixed()
    swapped = {
        **t,
        "a": jnp.float32(1.5),
        "b": jnp.asarray(t["b"]),
        "dev": np.full((2,), 2.0, np.float32),
        "big": jnp.asarray(t["big"]),
    }
    np.testing.assert_array_equal(np.asarray(cache(t)[0]), np.asarray(cache(swapped)[0]))
    assert (cache.compilations, len(cache)) == (1, 1)


def test_an_entry_refuses_arguments_of_another_structure():
    cache = StructureCache(total)
    entry = cache.get((np.ones(2, np.float32),))
    with pytest.raises(ValueError, match="another structure"):
        entry.arguments((np.ones(3, np.float32),))
    with pytest.raises(ValueError, match="another structure"):
        entry.arguments((np.ones(2, np.float32), np.ones(2, np.float32)))
