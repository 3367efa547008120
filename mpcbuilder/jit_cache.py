"""A bounded, counted jit cache keyed by structure.

``jax.jit`` already caches by the treedef of its arguments, but without a bound we control
and without a count of compilations. :class:`StructureCache` keeps one jitted function per
argument structure (the treedef: which primitives, how many slots, the horizon, ...) in an
LRU of bounded size and counts traces, so "numbers never recompile, a new structure
compiles once" is something a test can assert.
"""

from __future__ import annotations

import collections
import logging
from collections.abc import Callable
from typing import Any

import jax

from mpcbuilder.compiler import compiler_options

log = logging.getLogger(__name__)


class StructureCache:
    """Jit ``fn`` once per argument structure, LRU-bounded, counting compilations.

    Args:
      fn: a pure function of pytrees.
      maxsize: how many structures to keep compiled; the least recently used is dropped.
      name: label for log messages.
      **jit_kwargs: passed to :func:`jax.jit` (e.g. ``donate_argnums``); the default
        ``compiler_options`` are :func:`mpcbuilder.compiler.compiler_options`.
    """

    def __init__(self, fn: Callable[..., Any], maxsize: int = 32, name: str = "", **jit_kwargs):
        if maxsize < 1:
            raise ValueError("maxsize must be >= 1")
        self._fn = fn
        self._jit_kwargs = jit_kwargs
        self.maxsize = maxsize
        self.name = name or getattr(fn, "__name__", "fn")
        self._cache: collections.OrderedDict[Any, Callable[..., Any]] = collections.OrderedDict()
        #: Number of traces (= XLA compilations) so far, over all structures.
        self.compilations = 0
        #: Number of structures dropped from the cache because it was full.
        self.evictions = 0

    def _traced(self, *args: Any) -> Any:
        # Runs only while tracing: a side effect that counts compilations.
        self.compilations += 1
        log.info("%s: compiling structure #%d", self.name, self.compilations)
        return self._fn(*args)

    def get(self, *args: Any) -> Callable[..., Any]:
        """The jitted function for the structure of ``args`` (created if needed)."""
        key = jax.tree.structure(args)
        fn = self._cache.get(key)
        if fn is None:
            # A fresh wrapper per structure: when evicted, its compiled code can be freed.
            def wrapper(*a: Any) -> Any:
                return self._traced(*a)

            kwargs = {"compiler_options": compiler_options(), **self._jit_kwargs}
            fn = jax.jit(wrapper, **kwargs)
            self._cache[key] = fn
            if len(self._cache) > self.maxsize:
                self._cache.popitem(last=False)
                self.evictions += 1
        else:
            self._cache.move_to_end(key)
        return fn

    def __call__(self, *args: Any) -> Any:
        return self.get(*args)(*args)

    def __len__(self) -> int:
        return len(self._cache)

    def clear(self) -> None:
        self._cache.clear()


def enable_persistent_cache(path: str | None = None) -> str:
    """Opt in to JAX's persistent compilation cache, so a second process starts warm.

    Args:
      path: cache directory; default ``$MPCBUILDER_COMPILE_CACHE`` or
        ``~/.cache/mpcbuilder/jax``.

    Returns:
      The directory used.
    """
    import os

    path = (
        path
        or os.environ.get("MPCBUILDER_COMPILE_CACHE")
        or os.path.expanduser("~/.cache/mpcbuilder/jax")
    )
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    # Cache every program: a control step compiles in about a second, under JAX's default
    # threshold, yet that second is what a fresh process wants to skip.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path
