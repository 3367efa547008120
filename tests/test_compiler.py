"""mpcbuilder.compiler: the library's steps compile with its XLA:CPU options, nothing else does."""

import logging

import jax
import jax.numpy as jnp
import pytest

from mpcbuilder import compiler
from mpcbuilder.jit_cache import StructureCache


def _row_sums(x):
    # A reduction over a short minor axis: what a vmapped constraint count lowers to.
    return jnp.sum(x[:, None] * jnp.arange(6.0, dtype=x.dtype), axis=1)


def _compiled_text(fn, *args) -> str:
    return fn.lower(*args).compile().as_text()


@pytest.mark.skipif(jax.default_backend() != "cpu", reason="machine: the options are XLA:CPU's")
def test_library_steps_compile_without_ynn_fusions_and_plain_jit_is_untouched():
    x = jnp.ones((4096,), jnp.float32)
    cache = StructureCache(_row_sums)
    assert compiler.compiler_options() == compiler.CPU_OPTIONS
    assert "__ynn_fusion" not in _compiled_text(cache.get(x), x)
    # The user's own programs keep XLA's defaults (the options are per executable).
    assert "__ynn_fusion" in _compiled_text(jax.jit(_row_sums), x)


def test_an_option_this_jaxlib_rejects_is_dropped_with_a_warning(monkeypatch, caplog):
    monkeypatch.setattr(compiler, "CPU_OPTIONS", {"xla_cpu_no_such_option_for_test": True})
    with caplog.at_level(logging.WARNING, logger="mpcbuilder.compiler"):
        options = compiler.compiler_options()
    if jax.default_backend() == "cpu":
        assert options == {}
        assert "rejects the XLA options" in caplog.text
    # The cache still compiles (with XLA's defaults) and computes the same numbers.
    x = jnp.arange(8.0, dtype=jnp.float32)
    assert jnp.allclose(StructureCache(_row_sums)(x), _row_sums(x))


def test_emptied_options_mean_xla_defaults(monkeypatch):
    monkeypatch.setattr(compiler, "CPU_OPTIONS", {})
    assert compiler.compiler_options() == {}
