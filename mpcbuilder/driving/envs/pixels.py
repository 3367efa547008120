"""World metres to bird's-eye-view pixels: :class:`PixelTransform` (plain NumPy)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

__all__ = ["PixelTransform"]


@dataclasses.dataclass(frozen=True)
class PixelTransform:
    """World metres -> frame pixels for a frame rendered with the ego at ``center``.

    ``pixel = (world - origin) * scaling`` with ``origin = center - centering * size /
    scaling``: column from x, row from y (both increase right / down; lane 0 is at the top).
    highway-env truncates to integers when drawing; this returns floats (< 1 px apart).

    Attributes:
      center: world ``(x, y)`` the frame is centred on (the ego's position at render time).
      scaling: pixels per metre.
      width, height: frame size [px].
      centering: fractions of (width, height) where ``center`` is drawn.

    Example:
      >>> tf = PixelTransform(center=(100.0, 4.0), scaling=5.0, width=800, height=200)
      >>> tf([[100.0, 4.0], [110.0, 8.0]]).tolist()
      [[400.0, 100.0], [450.0, 120.0]]
    """

    center: tuple[float, float]
    scaling: float
    width: int
    height: int
    centering: tuple[float, float] = (0.5, 0.5)

    @property
    def origin(self) -> np.ndarray:
        """World ``(x, y)`` of pixel ``(0, 0)``."""
        size = np.array([self.width, self.height], dtype=np.float64)
        return (
            np.asarray(self.center, np.float64) - np.asarray(self.centering) * size / self.scaling
        )

    def __call__(self, xy: Sequence | np.ndarray) -> np.ndarray:
        """Map ``(..., 2)`` world points to ``(..., 2)`` pixel ``(column, row)`` floats."""
        return (np.asarray(xy, dtype=np.float64) - self.origin) * self.scaling

    def inverse(self, px: Sequence | np.ndarray) -> np.ndarray:
        """Map ``(..., 2)`` pixel ``(column, row)`` back to world ``(x, y)``."""
        return np.asarray(px, dtype=np.float64) / self.scaling + self.origin
