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
import math
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from mpcbuilder.compiler import compiler_options

log = logging.getLogger(__name__)


_HOST = (np.ndarray, np.generic)
#: Arrays of up to this many elements are packed; bigger ones (a nominal input sequence,
#: a reference path) pass as they are, where one transfer is a small share of their cost.
PACK_MAX = 64

Layout = tuple[tuple[np.dtype, tuple[int, ...]] | None, ...]


class Packing:
    """How one structure's small leaves travel to the device: one buffer per dtype.

    Why: the library keeps its numbers as host NumPy (building primitives every control
    step must be cheap), and ``jax.jit`` transfers each NumPy leaf with a device put of
    its own, about 1.7 us apiece on the CI machine class: some 60 us of a step on the
    paper's OCP (36 leaves) that does 0.5 ms of work at K = 1024. Concatenating them on the
    host and slicing them apart inside the compiled program moves them in a few transfers.
    XLA fuses the slices into the kernels that read them, except where a loop or a
    conditional takes them as operands: the library's rollouts and the switcher pass their
    numbers in as one vector for that (``_pytree.one_vector``), but XLA:CPU still hoists
    the slices out of the switcher's conditional, so the MPC Builder step compiles about
    0.6 s slower packed and runs 10 % faster (README, Benchmarks: ``--no-packing``).

    What is packed: NumPy arrays and scalars of up to :data:`PACK_MAX` elements and, on the
    CPU backend, device arrays of that size too (their memory is host memory there, so
    reading one is a copy of a few bytes; it does wait until the array is computed, so a
    step fed the previous step's state starts after that step ends). A leaf's representation
    therefore never decides the layout: a number given as NumPy one step and as a jax
    array the next reuses the compiled program, as it would under ``jax.jit``. On other
    backends device arrays pass as they are (reading them would wait on the device), and
    a leaf switching between NumPy and a device array there compiles once per form.
    Packed leaves arrive strongly typed (the library converts its numbers to strong
    float32 anyway, see ``_pytree.as_float``).
    """

    def __init__(self, treedef: Any, layout: Layout):
        self.treedef = treedef
        self.layout = layout
        groups: dict[np.dtype, list[int]] = {}
        for i, entry in enumerate(layout):
            if entry is not None:
                groups.setdefault(entry[0], []).append(i)
        self.dtypes = tuple(sorted(groups, key=str))
        self.host = tuple(tuple(groups[d]) for d in self.dtypes)
        self.other = tuple(i for i, entry in enumerate(layout) if entry is None)

    @staticmethod
    def layout_of(leaves: list[Any], device_too: bool) -> Layout:
        """Per leaf: ``(dtype, shape)`` of a leaf that is packed, None for the rest."""
        return tuple(
            (x.dtype, x.shape)
            if (
                isinstance(x, _HOST)
                or (
                    device_too
                    and isinstance(x, jax.Array)
                    and not isinstance(x, jax.core.Tracer)
                    and isinstance(x.dtype, np.dtype)  # not a PRNG key's extended dtype
                )
            )
            and x.size <= PACK_MAX
            else None
            for x in leaves
        )

    def pack(self, leaves: list[Any]) -> tuple[tuple[np.ndarray, ...], tuple[Any, ...]]:
        """``(buffers, others)``: one flat host buffer per dtype, the other leaves as they are."""
        # concatenate(axis=None) ravels as it goes: 9 us for the paper OCP's 34 float
        # leaves, where ravelling each first took 16.
        buffers = tuple(np.concatenate([leaves[i] for i in idx], axis=None) for idx in self.host)
        return buffers, tuple(leaves[i] for i in self.other)

    def unpack(self, buffers: tuple[Any, ...], others: tuple[Any, ...]) -> Any:
        """The original arguments from :meth:`pack`'s output (inside the traced program)."""
        leaves: list[Any] = [None] * len(self.layout)
        for buffer, idx in zip(buffers, self.host, strict=True):
            offset = 0
            for i in idx:
                shape = self.layout[i][1]
                size = math.prod(shape)
                leaves[i] = buffer[offset : offset + size].reshape(shape)
                offset += size
        for i, leaf in zip(self.other, others, strict=True):
            leaves[i] = leaf
        return jax.tree.unflatten(self.treedef, leaves)


class Entry:
    """One structure's compiled function, called with the original arguments.

    ``trace(*args)`` and ``lower(*args)`` give JAX's AOT stages of the program; the
    compiled program takes :meth:`arguments` ``(buffers, others)``, not the original
    arguments.
    """

    def __init__(self, jitted: Any, packing: Packing, device_too: bool):
        self.jitted = jitted
        self.packing = packing
        self.device_too = device_too

    def arguments(self, *args: Any) -> tuple[tuple[np.ndarray, ...], tuple[Any, ...]]:
        """What the compiled program takes for ``args`` (which must have this structure)."""
        leaves, treedef = jax.tree.flatten(args)
        layout = Packing.layout_of(leaves, self.device_too)
        if treedef != self.packing.treedef or layout != self.packing.layout:
            raise ValueError(f"arguments of another structure than this entry's ({treedef})")
        return self.packing.pack(leaves)

    def trace(self, *args: Any) -> Any:
        """``jax.jit(...).trace`` of this entry's program for ``args``."""
        return self.jitted.trace(*self.arguments(*args))

    def lower(self, *args: Any) -> Any:
        """``trace(*args).lower()``."""
        return self.trace(*args).lower()

    def __call__(self, *args: Any) -> Any:
        return self.jitted(*self.arguments(*args))


class StructureCache:
    """Jit ``fn`` once per argument structure, LRU-bounded, counting compilations.

    The key is the arguments' treedef plus the dtypes and shapes of their small array
    leaves, which travel to the device packed into one buffer per dtype (see
    :class:`Packing`); PRNG keys, large arrays and Python scalars pass as they are.

    Args:
      fn: a pure function of pytrees.
      maxsize: how many structures to keep compiled; the least recently used is dropped.
      name: label for log messages.
      **jit_kwargs: passed to :func:`jax.jit` of the packed program ``(buffers, others)``;
        the default ``compiler_options`` are :func:`mpcbuilder.compiler.compiler_options`.
    """

    def __init__(self, fn: Callable[..., Any], maxsize: int = 32, name: str = "", **jit_kwargs):
        if maxsize < 1:
            raise ValueError("maxsize must be >= 1")
        self._fn = fn
        self._jit_kwargs = jit_kwargs
        self.maxsize = maxsize
        self.name = name or getattr(fn, "__name__", "fn")
        self._cache: collections.OrderedDict[Any, Entry] = collections.OrderedDict()
        #: Number of traces (= XLA compilations) so far, over all structures.
        self.compilations = 0
        #: Number of structures dropped from the cache because it was full.
        self.evictions = 0
        self._device_too: bool | None = None  # pack small device arrays too (CPU backend)

    def _entry(self, leaves: list[Any], treedef: Any) -> Entry:
        if self._device_too is None:  # decided at the first call: importing starts no JAX
            self._device_too = jax.default_backend() == "cpu"
        layout = Packing.layout_of(leaves, self._device_too)
        key = (treedef, layout)
        entry = self._cache.get(key)
        if entry is None:
            packing = Packing(treedef, layout)

            # A fresh function per structure: when evicted, its compiled code can be freed.
            def program(buffers: Any, others: Any) -> Any:
                # Runs only while tracing: a side effect that counts compilations.
                self.compilations += 1
                log.info("%s: compiling structure #%d", self.name, self.compilations)
                return self._fn(*packing.unpack(buffers, others))

            kwargs = {"compiler_options": compiler_options(), **self._jit_kwargs}
            entry = Entry(jax.jit(program, **kwargs), packing, self._device_too)
            self._cache[key] = entry
            if len(self._cache) > self.maxsize:
                self._cache.popitem(last=False)
                self.evictions += 1
        else:
            self._cache.move_to_end(key)
        return entry

    def get(self, *args: Any) -> Entry:
        """The compiled entry for the structure of ``args`` (created if needed)."""
        leaves, treedef = jax.tree.flatten(args)
        return self._entry(leaves, treedef)

    def __call__(self, *args: Any) -> Any:
        leaves, treedef = jax.tree.flatten(args)
        entry = self._entry(leaves, treedef)
        return entry.jitted(*entry.packing.pack(leaves))

    def __len__(self) -> int:
        return len(self._cache)

    def clear(self) -> None:
        self._cache.clear()


def enable_persistent_cache(path: str | None = None) -> str | None:
    """Turn on JAX's persistent compilation cache, so a second process starts warm.

    The directory is, first found: ``path``; ``$MPCBUILDER_COMPILE_CACHE``;
    ``$XDG_CACHE_HOME/mpcbuilder/jax``; ``~/.cache/mpcbuilder/jax``. It is created if
    needed and must be writable: otherwise this warns (``RuntimeWarning``, saying why) and
    returns None, and the process compiles as usual. JAX keys its entries by the program,
    the JAX/XLA versions and the compile options, so a cache left by another version
    misses rather than loads; an unreadable entry is recompiled (JAX warns).

    Call it before the first compilation you want cached: JAX opens its cache once per
    process, at the first compilation after a directory is set.

    Not doctested: it changes the process's JAX configuration. Typical use, first thing in
    a script: ``print("compile cache:", enable_persistent_cache())``.

    Args:
      path: cache directory (a string or path-like); None for the default above.

    Returns:
      The directory used (absolute), or None when it cannot be used.
    """
    import os
    import tempfile
    import warnings

    if path is None or str(path) == "":
        cache_home = os.environ.get("XDG_CACHE_HOME") or os.path.join("~", ".cache")
        path = os.environ.get("MPCBUILDER_COMPILE_CACHE") or os.path.join(
            cache_home, "mpcbuilder", "jax"
        )
    path = os.path.abspath(os.path.expanduser(os.fspath(path)))
    try:
        os.makedirs(path, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):  # writable? (os.access is True for root)
            pass
    except OSError as err:
        warnings.warn(
            f"persistent compilation cache off: cannot use {path!r} ({err}); "
            "set MPCBUILDER_COMPILE_CACHE to a writable folder",
            RuntimeWarning,
            stacklevel=2,
        )
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    # Cache every program: a control step compiles in about a second, under JAX's default
    # threshold, yet that second is what a fresh process wants to skip.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    log.info("persistent compilation cache: %s", path)
    return path
