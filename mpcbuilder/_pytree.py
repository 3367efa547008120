"""Frozen dataclass pytrees: numbers are leaves, structure is static.

This is equinox's data model without the dependency: ``jax.tree_util.register_dataclass``
on a frozen dataclass, fields marked ``static()`` go into the treedef (and therefore the
jit cache key), every other field is a leaf.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

T = TypeVar("T")

DTYPE = jnp.float32


def static(default: Any = dataclasses.MISSING, **kwargs: Any) -> Any:
    """A dataclass field that is part of the structure (hashed into the jit cache key)."""
    return dataclasses.field(default=default, metadata={"static": True}, **kwargs)


def pytree_dataclass(cls: type[T]) -> type[T]:
    """Make ``cls`` a frozen dataclass registered as a pytree (static fields via ``static()``)."""
    cls = dataclasses.dataclass(frozen=True, eq=False)(cls)
    return jax.tree_util.register_dataclass(cls)


def as_float(value: Any) -> Any:
    """Convert a Python number / sequence / NumPy array to a float32 NumPy array.

    Anything else (a jax Array, a tracer, or the placeholder objects JAX passes when it
    unflattens a treedef) is returned unchanged, so this is safe inside ``__post_init__``.
    Strong float32 matters: a weakly typed Python float and a float32 array give different
    jit cache keys, so a reference speed given as ``25`` one step and ``25.0`` the next
    would otherwise recompile.
    """
    if isinstance(value, (bool, int, float, np.ndarray, np.number, list, tuple)):
        # Host NumPy, not a device array: building primitives every control step must be
        # cheap (np.asarray is ~1 us, jnp.asarray ~10 us); jit transfers it at dispatch.
        return np.asarray(value, dtype=np.float32)
    if isinstance(value, jax.Array) and not isinstance(value, jax.core.Tracer):
        if value.dtype != DTYPE or getattr(value, "weak_type", False):
            return jnp.asarray(value, dtype=DTYPE)
    return value


def as_bool(value: Any) -> Any:
    """Like :func:`as_float` for boolean masks."""
    if isinstance(value, (bool, np.ndarray, np.bool_, list, tuple)):
        return np.asarray(value, dtype=bool)
    return value


def is_concrete(value: Any) -> bool:
    """True for arrays whose values are known (not tracers, not unflatten placeholders)."""
    return isinstance(value, (np.ndarray, np.number)) or (
        isinstance(value, jax.Array) and not isinstance(value, jax.core.Tracer)
    )


def is_known_zero(value: Any) -> bool:
    """True when ``value`` is a concrete number (or array) that is all zeros.

    For fields whose *presence* is structure (a term compiled in only when its weight is
    nonzero) while the weight itself is a traced number: a tracer is never a known zero.
    """
    if isinstance(value, (bool, int, float)):
        return value == 0
    return is_concrete(value) and not np.any(np.asarray(value))


def owner_name(obj: Any) -> str:
    """How an error message names ``obj``: its ``name`` if it has a str one, else its class."""
    name = getattr(obj, "name", None)
    cls = type(obj).__name__
    return f"{cls} {name!r}" if isinstance(name, str) and name != cls else cls


def convert_fields(obj: Any, floats: tuple[str, ...] = (), bools: tuple[str, ...] = ()) -> None:
    """Convert the named fields of a frozen dataclass in place (for ``__post_init__``).

    Raises:
      TypeError: a float field holds something that is not a number (a string, say),
        naming the owner and the field.
      ValueError: a concrete float field holds NaN. NaN is never a meaningful parameter
        and would silently turn every sample cost into the same sentinel; ``inf`` is
        allowed (Table I's ``brake_decel = inf``, unbounded inputs).
    """
    for name in floats:
        value = getattr(obj, name)
        try:
            if isinstance(value, (str, bytes)):  # as_float would pass it on unchanged
                raise TypeError(type(value).__name__)
            value = as_float(value)
        except (TypeError, ValueError) as e:
            raise TypeError(
                f"{owner_name(obj)}.{name} must be a number or an array of numbers, "
                f"got {value!r} ({type(value).__name__})"
            ) from e
        if isinstance(value, np.ndarray) and np.isnan(value).any():
            raise ValueError(f"{owner_name(obj)}.{name} is NaN: {value.tolist()}")
        object.__setattr__(obj, name, value)
    for name in bools:
        object.__setattr__(obj, name, as_bool(getattr(obj, name)))


def check_shape(owner: str, name: str, value: Any, shape: tuple[int, ...]) -> None:
    """Raise a clear ValueError if a concrete leaf has the wrong shape (tracers pass)."""
    if is_concrete(value) and tuple(np.shape(value)) != tuple(shape):
        raise ValueError(f"{owner}.{name} must have shape {shape}, got {tuple(np.shape(value))}")


def has_tracer(tree: Any) -> bool:
    """True when any leaf of ``tree`` is a JAX tracer (the call runs inside a trace)."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(tree))


def per_input(owner: str, name: str, value: Any, n_u: int) -> Any:
    """A per-input number checked against ``n_u`` inputs: a scalar (for every input) or
    ``n_u`` values. Tracers pass unchecked.

    Raises:
      ValueError: ``value`` has another length, naming ``owner.name``.
    """
    if is_concrete(value) and np.ndim(value) != 0 and tuple(np.shape(value)) != (n_u,):
        raise ValueError(
            f"{owner}.{name} has shape {tuple(np.shape(value))}: give a scalar (used for "
            f"every input) or one value per input, shape ({n_u},)"
        )
    return value


def one_vector(tree: Any) -> tuple[Any, Any]:
    """``tree``'s numbers as one flat vector, and the function that rebuilds ``tree``.

    For the arrays a ``lax.scan`` body (or a ``lax.switch`` branch) closes over: JAX hands
    each one to XLA's while loop (or conditional) as an operand of its own, and XLA:CPU
    materialises every operand before the loop. With the library's steps taking their
    numbers packed into one buffer (``jit_cache.Packing``) that is a slice kernel per
    number, about 30 for the paper's OCP, each compiled on its own and run every step.
    Closing over one vector and rebuilding the tree inside leaves one operand, and the
    slices fuse into the kernels that read them. Booleans and integers travel as float32
    (exact for masks and for integers below 2**24) and come back in their own dtype.
    """
    return ravel_pytree(tree)
