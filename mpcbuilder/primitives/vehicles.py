"""The safety primitive for surrounding vehicles (Table I, PV), in fixed slots."""

from __future__ import annotations

from typing import Literal

import jax.numpy as jnp
import numpy as np

from mpcbuilder._pytree import check_shape, convert_fields, pytree_dataclass, static
from mpcbuilder.primitive import Array, Primitive, Shape, Stage, State

#: Longitudinal and lateral semi-axes of the default keep-out ellipse [m].
ELLIPSE_AXES = (8.0, 3.0)


def turned_half_extents(cos_abs: Array, sin_abs: Array, length: Array, width: Array):
    """Half-extents ``(along x, along y)`` of the axis-aligned box around a ``length x
    width`` body turned to a heading with ``|cos| = cos_abs`` and ``|sin| = sin_abs``.

    Plain arithmetic, so NumPy arrays give NumPy arrays (the host's near-miss metric)
    and JAX arrays JAX arrays (this primitive, the in-graph metric).

    Example:
      >>> turned_half_extents(0.8, 0.6, 5.0, 2.0)  # 2.5 * 0.8 + 1 * 0.6, 2.5 * 0.6 + 1 * 0.8
      (2.6, 2.3)
    """
    half_l, half_w = length / 2, width / 2
    return half_l * cos_abs + half_w * sin_abs, half_l * sin_abs + half_w * cos_abs


@pytree_dataclass
class SurroundingVehicles(Primitive):
    """``n_slots`` parallel-vehicle safety primitives (Table I, PV) with an activity mask.

    Each slot owns ``X_pv = (x_pv, y_pv, vx_pv, vy_pv)`` with the constant-velocity model
    ``f_pv`` and contributes one inequality. Traffic changes every step; the structure
    must not, so the number of slots is static and empty slots are masked (an inactive
    slot reports ``g = -1``, always satisfied, and its state still moves but is ignored).

    Two shapes of the keep-out region (static ``shape``):

    * ``"euclidean"``: Table I exactly, ``g = d_safe - sqrt(dx^2 + dy^2)``. With 5 m x 2 m
      cars and 4 m lanes there is no good radius: collision-free needs ``d_safe > 5.4`` m,
      driving beside a car in the next lane (4 m apart) needs ``d_safe < 4`` m.
    * ``"ellipse"`` (default, used by the highway loop):
      ``g = a * (1 - sqrt((dx / a)^2 + (dy / b)^2))`` with semi-axes ``(a, b) = (8, 3)`` m,
      centre to centre. It covers the collision rectangle (|dx| < 5, |dy| < 2) and allows a
      car alongside at 4 m; ``g`` is in metres of longitudinal intrusion on the centre line.

    Both are centre to centre and blind to heading, so a body turned by ``theta`` reaches
    ``L/2 |sin theta|`` further sideways than the region assumes (0.37 m at 0.15 rad, a
    lane change's heading for 5 m cars). With ``heading`` naming the ego's heading state,
    each axis's distance first loses how much the two bodies' bounding boxes grew by
    turning (the ego by its heading, a car by ``atan2(vy, vx)``), so the region that
    covered the straight cars covers the turned ones too; straight, nothing changes.

    State names are prefixed with ``name`` (``pv_x``, ``pv_y``, ``pv_vx``, ``pv_vy``),
    so two groups with different names can be composed.

    Attributes:
      x, y, vx, vy: the vehicles' current positions [m] and velocities [m/s], ``(n_slots,)``.
      active: which slots hold a vehicle, ``(n_slots,)`` bool.
      d_safe: radius of the Euclidean form [m], default 6.
      axes: semi-axes of the ellipse form [m], default ``(8, 3)``.
      n_slots: number of slots (static), default 6 (the paper's maximum).
      shape: ``"ellipse"`` or ``"euclidean"`` (static).
      heading: the ego state holding its heading [rad], e.g. ``"theta"`` of
        :class:`~mpcbuilder.primitives.KinematicBicycle`, to account for turned bodies;
        None (default) for the centre-to-centre region (static).
      body: ``(length, width)`` of the cars' bodies [m] for ``heading``, default (5, 2).
    """

    x: Array | None = None
    y: Array | None = None
    vx: Array | None = None
    vy: Array | None = None
    active: Array | None = None
    d_safe: Array = 6.0
    axes: Array = ELLIPSE_AXES
    body: Array = (5.0, 2.0)
    n_slots: int = static(6)
    shape: Literal["ellipse", "euclidean"] = static("ellipse")
    name: str = static("pv")
    heading: str | None = static(None)

    def __post_init__(self) -> None:
        if self.shape not in ("ellipse", "euclidean"):
            raise ValueError(f"shape must be 'ellipse' or 'euclidean', got {self.shape!r}")
        for f in ("x", "y", "vx", "vy"):
            if getattr(self, f) is None:
                object.__setattr__(self, f, np.zeros((self.n_slots,), np.float32))
        if self.active is None:
            object.__setattr__(self, "active", np.zeros((self.n_slots,), bool))
        convert_fields(self, ("x", "y", "vx", "vy", "d_safe", "axes", "body"), bools=("active",))
        cls = type(self).__name__
        for f in ("x", "y", "vx", "vy", "active"):
            check_shape(cls, f, getattr(self, f), (self.n_slots,))
        check_shape(cls, "axes", self.axes, (2,))
        check_shape(cls, "body", self.body, (2,))

    def _names(self) -> tuple[str, str, str, str]:
        n = self.name
        return (f"{n}_x", f"{n}_y", f"{n}_vx", f"{n}_vy")

    def state_spec(self) -> dict[str, Shape]:
        return {k: (self.n_slots,) for k in self._names()}

    def required_states(self) -> dict[str, Shape]:
        out = {"x": (), "y": ()}
        if self.heading is not None:
            out[self.heading] = ()
        return out

    def inequality_names(self) -> tuple[str, ...]:
        return tuple(f"slot[{i}]" for i in range(self.n_slots))

    def initial_state(self) -> dict[str, Array]:
        return dict(zip(self._names(), (self.x, self.y, self.vx, self.vy), strict=True))

    def dynamics(self, x: State, u: Array) -> dict[str, Array]:
        kx, ky, kvx, kvy = self._names()
        zeros = jnp.zeros_like(x[kvx])
        return {kx: x[kvx], ky: x[kvy], kvx: zeros, kvy: zeros}

    def distance_margin(self, s: Stage) -> Array:
        """Per-slot ``g`` before masking (positive inside the keep-out region)."""
        kx, ky, kvx, kvy = self._names()
        dx = s.x["x"] - s.x[kx]
        dy = s.x["y"] - s.x[ky]
        if self.heading is not None:
            theta = s.x[self.heading]
            ego_x, ego_y = self._growth(jnp.abs(jnp.cos(theta)), jnp.abs(jnp.sin(theta)))
            # a car's heading is its velocity's: |cos| = |vx| / |v|, no trig per slot
            vx, vy = s.x[kvx], s.x[kvy]
            speed = jnp.hypot(vx, vy)
            moving = speed > 0.0
            per = 1.0 / jnp.where(moving, speed, 1.0)
            car_x, car_y = self._growth(
                jnp.where(moving, jnp.abs(vx) * per, 1.0), jnp.abs(vy) * per
            )
            dx = jnp.maximum(jnp.abs(dx) - (ego_x + car_x), 0.0)
            dy = jnp.maximum(jnp.abs(dy) - (ego_y + car_y), 0.0)
        if self.shape == "euclidean":
            return self.d_safe - jnp.sqrt(dx * dx + dy * dy + 1e-12)
        a, b = self.axes[0], self.axes[1]
        r = jnp.sqrt((dx / a) ** 2 + (dy / b) ** 2 + 1e-12)
        return a * (1.0 - r)

    def _growth(self, cos_abs: Array, sin_abs: Array) -> tuple[Array, Array]:
        """How much a body's bounding box grows along x and y when turned (never
        negative: turning a 5 m x 2 m body by more than 0.76 rad shortens its x-extent,
        which is not counted)."""
        length, width = self.body[0], self.body[1]
        hx, hy = turned_half_extents(cos_abs, sin_abs, length, width)
        return jnp.maximum(hx - length / 2, 0.0), jnp.maximum(hy - width / 2, 0.0)

    def inequality(self, s: Stage) -> Array:
        return jnp.where(self.active, self.distance_margin(s), -1.0)
