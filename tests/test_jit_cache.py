"""StructureCache: one compiled function per argument structure, LRU-bounded, counted."""

from __future__ import annotations

import logging

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpcbuilder import OCP, StructureCache
from mpcbuilder.primitives import ConstantSpeed, KinematicBicycle, SurroundingVehicles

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
    assert cache.get(A) is cache.get((jnp.zeros(2),))  # one jitted function per structure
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
    """Same treedef, new abstract value (dtype, shape, weak type): jit retraces, counted."""
    cache = StructureCache(total)
    cache((jnp.ones(2),))
    cache((jnp.ones(2, jnp.int32),))
    cache((jnp.ones(3),))
    cache((jnp.full(3, 1.0),))  # weakly typed: why primitives convert their numbers
    assert len(cache) == 1
    assert cache.compilations == 4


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
