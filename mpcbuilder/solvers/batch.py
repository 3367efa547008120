"""Batches: B problems of one structure solved in one call, ``vmap``-ed over the problems.

Problems of one structure (the same primitives, slot counts and horizon) differ only in
their numbers: start states, references, obstacle positions, weights. :func:`stack` puts
B such OCPs into one pytree, their leaves stacked along a new leading axis, and refuses
mixed structures. :class:`BatchSolver` runs a solver's pure step ``vmap``-ed over that
axis, one compiled program per (structure, B): new numbers never recompile.

Example:
  >>> from mpcbuilder import MPPI, OCP
  >>> from mpcbuilder.primitives import ConstantSpeed, KinematicBicycle, LaneKeep
  >>> ocps = [OCP(KinematicBicycle() + LaneKeep(y_ref=y) + ConstantSpeed()) for y in (0, 4)]
  >>> batch = BatchSolver(MPPI(num_samples=64))
  >>> stacked = stack(ocps)
  >>> states = batch.init(stacked, keys=[0, 1])
  >>> x0s = [{"x": 0.0, "y": y, "theta": 0.0, "v": 25.0} for y in (1.0, 3.0)]
  >>> results, states = batch.step(stacked, states, x0s)
  >>> results.u.shape, batch.compilations
  ((2, 2), 1)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mpcbuilder._pytree import as_float
from mpcbuilder.jit_cache import StructureCache
from mpcbuilder.ocp import OCP


class StructureMismatch(ValueError):
    """Trees given to :func:`stack` do not share one structure (treedef, shapes, dtypes)."""


@jax.tree_util.register_pytree_node_class
class Stacked:
    """B pytrees of one structure, kept as their treedef and their stacked leaves.

    Why not the stacked tree itself: a primitive checks its fields' shapes when it is
    built, and a field with a leading batch axis fails that check. Inside the batched
    step every problem's own leaves are unflattened into an ordinary OCP.

    Attributes:
      treedef: the common structure (static: part of the compile cache key).
      leaves: one array per leaf, ``(B, *leaf_shape)``.
    """

    def __init__(self, treedef: Any, leaves: Sequence[Any]):
        self.treedef = treedef
        self.leaves = tuple(leaves)

    def tree_flatten(self) -> tuple[tuple[Any, ...], Any]:
        return self.leaves, self.treedef

    @classmethod
    def tree_unflatten(cls, treedef: Any, leaves: Sequence[Any]) -> Stacked:
        return cls(treedef, leaves)

    def unstacked(self) -> Any:
        """The tree itself, for leaves without the batch axis (inside ``vmap``)."""
        return jax.tree.unflatten(self.treedef, self.leaves)

    def __len__(self) -> int:
        return int(np.shape(self.leaves[0])[0]) if self.leaves else 0

    def __getitem__(self, i: int) -> Any:
        """Problem ``i`` as an ordinary tree (e.g. an :class:`~mpcbuilder.OCP`)."""
        return jax.tree.unflatten(self.treedef, [leaf[i] for leaf in self.leaves])


def _difference(first: Any, other: Any) -> str:
    """How ``other``'s structure differs from ``first``'s, in the user's terms."""
    if isinstance(first, OCP) and isinstance(other, OCP):
        if first.horizon != other.horizon:
            return f"horizon {other.horizon} where problem 0 has {first.horizon}"
        kinds = lambda ocp: [type(p).__name__ for p in ocp.model.parts()]  # noqa: E731
        if kinds(first) != kinds(other):
            return f"primitives {kinds(other)} where problem 0 has {kinds(first)}"
        for p, q in zip(first.model.parts(), other.model.parts(), strict=True):
            if jax.tree.structure(p) != jax.tree.structure(q):
                fields = [f.name for f in dataclasses.fields(p) if f.metadata.get("static")]
                diffs = [
                    f"{f}={getattr(q, f)!r} where problem 0 has {getattr(p, f)!r}"
                    for f in fields
                    if getattr(p, f) != getattr(q, f)
                ]
                return f"{type(p).__name__} {getattr(p, 'name', '')!r}: " + (
                    ", ".join(diffs) or "another structure"
                )
    text = f"{jax.tree.structure(other)} where problem 0 has {jax.tree.structure(first)}"
    return text if len(text) <= 400 else text[:400] + "..."


def _stack_column(column: Sequence[Any]) -> Any:
    if all(isinstance(x, (np.ndarray, np.generic, bool, int, float)) for x in column):
        out = np.stack([np.asarray(x) for x in column])
        # Python floats arrive as float64: the library's numbers are float32.
        return out.astype(np.float32) if out.dtype == np.float64 else out
    return jnp.stack([jnp.asarray(x) for x in column])


def _columns(trees: Sequence[Any]) -> tuple[Any, list[list[Any]]]:
    """The common treedef and the leaves column by column, or :class:`StructureMismatch`."""
    if len(trees) == 0:
        raise ValueError("stack needs at least one tree")
    paths_leaves, treedef = jax.tree_util.tree_flatten_with_path(trees[0])
    paths = [jax.tree_util.keystr(path) for path, _ in paths_leaves]
    columns = [[leaf] for _, leaf in paths_leaves]
    for i, tree in enumerate(trees[1:], start=1):
        leaves, other = jax.tree.flatten(tree)
        if other != treedef:
            raise StructureMismatch(
                f"problem {i} has another structure than problem 0: "
                f"{_difference(trees[0], tree)}; a batch holds one structure (solve the "
                f"others in a batch of their own)"
            )
        for path, column, leaf in zip(paths, columns, leaves, strict=True):
            a, b = column[0], leaf
            if np.shape(a) != np.shape(b) or _dtype(a) != _dtype(b):
                raise StructureMismatch(
                    f"problem {i}, leaf {path}: shape {np.shape(b)} {_dtype(b)} where "
                    f"problem 0 has {np.shape(a)} {_dtype(a)}"
                )
            column.append(leaf)
    return treedef, columns


def _dtype(x: Any) -> Any:
    if isinstance(x, float):
        return np.dtype(np.float32)  # as _stack_column stores it
    return getattr(x, "dtype", None) or np.asarray(x).dtype


def stack(trees: Sequence[Any]) -> Stacked:
    """Stack B trees of one structure (OCPs, typically) into one :class:`Stacked`.

    Args:
      trees: B pytrees with equal treedefs and equal leaf shapes and dtypes.

    Raises:
      StructureMismatch: naming the first problem that differs and how (its primitives
        or horizon, or the leaf whose shape or dtype differs).
    """
    treedef, columns = _columns(trees)
    return Stacked(treedef, [_stack_column(c) for c in columns])


def stack_leaves(trees: Sequence[Any]) -> Any:
    """Stack B trees into one tree of the same type, each leaf with a leading B axis.

    For containers without shape checks (solver states, ``x0`` dicts); OCPs go through
    :func:`stack`.
    """
    treedef, columns = _columns(trees)
    return jax.tree.unflatten(treedef, [_stack_column(c) for c in columns])


def _one(pure_step: Any):
    def step(params: Any, ocp: Stacked, state: Any, x0: Mapping[str, Any]) -> Any:
        return pure_step(params, ocp.unstacked(), state, x0)

    return step


class BatchSolver:
    """Solve B problems of one structure in one call: a solver's step ``vmap``-ed.

    Every problem keeps its own PRNG key and warm start, so problem ``i`` of a batch
    follows the same sequence as a separate solve from the same key, to float32
    rounding (the batched program reduces over samples in another order).

    Args:
      solver: ``MPPI`` or ``Shooting`` (any object with ``params``, ``init`` and a pure
        ``pure_step``); its parameters are shared by the batch.
      cache_size: how many (structure, B) programs to keep compiled.
    """

    def __init__(self, solver: Any, cache_size: int = 8):
        self.solver = solver
        batched = jax.vmap(_one(type(solver).pure_step), in_axes=(None, 0, 0, 0))
        self._step = StructureCache(batched, maxsize=cache_size, name="batch_step")

    @property
    def compilations(self) -> int:
        """How many batched steps were compiled (one per structure and batch size)."""
        return self._step.compilations

    def init(self, ocps: Stacked, keys: Sequence[Any] | None = None) -> Any:
        """The solver's initial state for every problem, stacked.

        Args:
          ocps: from :func:`stack`.
          keys: one seed (or PRNG key) per problem; default ``0, 1, ..., B - 1``.
        """
        n = len(ocps)
        keys = range(n) if keys is None else keys
        if len(keys) != n:
            raise ValueError(f"{len(keys)} keys for {n} problems")
        return stack_leaves([self.solver.init(ocps[i], k) for i, k in enumerate(keys)])

    def step(
        self,
        ocps: Stacked,
        states: Any,
        x0s: Mapping[str, Any] | Sequence[Mapping[str, Any]],
        params: Any = None,
    ) -> tuple[Any, Any]:
        """One step of every problem; returns the stacked results and states.

        Args:
          ocps: from :func:`stack`.
          states: from :meth:`init` or the previous step.
          x0s: the measured states, one dict per problem or one dict of ``(B,)`` arrays.
          params: the solver's parameters for the whole batch (default its own).
        """
        if not isinstance(x0s, Mapping):
            x0s = stack_leaves([{k: as_float(v) for k, v in x.items()} for x in x0s])
        else:
            x0s = {k: as_float(v) for k, v in x0s.items()}
        n = len(ocps)
        for name, value in x0s.items():
            if np.shape(value)[:1] != (n,):
                raise ValueError(f"x0s[{name!r}] has shape {np.shape(value)}, not ({n}, ...)")
        params = self.solver.params if params is None else params
        return self._step(params, ocps, states, x0s)
