"""Collisions of highway-env's ``Road.step``: pairs in list order, separating axes, impacts.

After every vehicle has moved, ``Road.step`` calls ``vehicles[i].handle_collisions(
vehicles[j], dt)`` for every pair ``i < j`` (NPC against NPC included). For a pair:

- a spherical pre-check skips it when ``|p_j - p_i| > (diag_i + diag_j) / 2 + v_i dt``;
- ``utils.are_polygons_intersecting`` runs the separating-axis test on the two rectangles
  (four edge normals of each, the closed 5-point polygons projected on each normal), with
  the displacements ``vel * dt`` (``vel = v (cos, sin)(heading)``) swept into the first
  interval: "intersecting" marks both cars crashed now; "will intersect" sets
  ``impact_i = T / 2`` and ``impact_j = -T / 2``, with ``T`` the smallest overlap (first
  axis on ties) along its normal oriented from ``j``'s centre to ``i``'s. The impact moves
  the car (and marks it crashed) at its next ``Vehicle.step``.

Order effect: a car in several "will intersect" pairs keeps the impact of the last pair
processed, which is its pair with the largest later partner if it has one, else its pair
with the largest earlier partner. The port computes every pair at once and applies that
rule with masks (no sequential loop).

Cost: the separating-axis test runs on each car's ``partners`` nearest later cars (not on
all ``N (N - 1) / 2`` pairs); the pre-check, which is cheap, runs on all pairs, and
:func:`collide` counts the pairs that passed it but were not among the nearest
(``missed``), so a caller can check that the shortcut lost nothing. ``partners=None``
tests every pair.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from mpcbuilder.driving.traffic.scene import Scene, replace

__all__ = ["DEFAULT_PARTNERS", "collide", "polygons"]

Array = Any

#: Later partners per car that get the separating-axis test.
DEFAULT_PARTNERS = 8


def polygons(scene: Scene) -> Array:
    """Each vehicle's rectangle as highway-env's ``RoadObject.polygon`` (4 corners).

    Args:
      scene: the scene.

    Returns:
      ``(N, 4, 2)`` corners (the closing fifth point of highway-env's polygon is the first).
    """
    hl, hw = scene.length / 2, scene.width / 2
    px = jnp.stack([-hl, -hl, hl, hl], axis=-1)
    py = jnp.stack([-hw, hw, hw, -hw], axis=-1)
    c, s = jnp.cos(scene.heading)[:, None], jnp.sin(scene.heading)[:, None]
    x = (c * px + -s * py) + scene.x[:, None]
    y = (s * px + c * py) + scene.y[:, None]
    return jnp.stack([x, y], axis=-1)


def _normals(poly: Array) -> Array:
    p1, p2 = poly, jnp.roll(poly, -1, axis=-2)
    n = jnp.stack([-p2[..., 1] + p1[..., 1], p2[..., 0] - p1[..., 0]], axis=-1)
    return n / jnp.sqrt(n[..., 0] * n[..., 0] + n[..., 1] * n[..., 1])[..., None]


def _interval_distance(min_a: Array, max_a: Array, min_b: Array, max_b: Array) -> Array:
    return jnp.where(min_a < min_b, min_b - max_a, min_a - max_b)


def _separating_axes(pa, pb, da, db):
    """``are_polygons_intersecting`` for one pair (vmapped): corners (4, 2), displacements."""
    axes = jnp.concatenate([_normals(pa), _normals(pb)])  # (8, 2)
    proj_a = pa[None, :, 0] * axes[:, None, 0] + pa[None, :, 1] * axes[:, None, 1]
    proj_b = pb[None, :, 0] * axes[:, None, 0] + pb[None, :, 1] * axes[:, None, 1]
    min_a, max_a = proj_a.min(axis=1), proj_a.max(axis=1)
    min_b, max_b = proj_b.min(axis=1), proj_b.max(axis=1)
    intersecting = jnp.all(_interval_distance(min_a, max_a, min_b, max_b) <= 0)
    vp = axes[:, 0] * (da[0] - db[0]) + axes[:, 1] * (da[1] - db[1])
    min_a = jnp.where(vp < 0, min_a + vp, min_a)
    max_a = jnp.where(vp < 0, max_a, max_a + vp)
    distance = _interval_distance(min_a, max_a, min_b, max_b)
    will = jnp.all(distance <= 0)
    k = jnp.argmin(jnp.abs(distance))  # the first axis on ties, as the strict "<" loop
    centre = (((pa[0] + pa[1]) + pa[2]) + pa[3]) / 4 - (((pb[0] + pb[1]) + pb[2]) + pb[3]) / 4
    axis = axes[k]
    axis = jnp.where(centre[0] * axis[0] + centre[1] * axis[1] > 0, axis, -axis)
    return intersecting, will, jnp.abs(distance[k]) * axis


def collide(
    scene: Scene, dt: Array, partners: int | None = DEFAULT_PARTNERS
) -> tuple[Scene, Array]:
    """``Road.step``'s collision pass on the moved vehicles.

    Args:
      scene: the scene after every vehicle's ``step``.
      dt: time step [s] (the displacements are ``vel * dt``).
      partners: later cars per car given the separating-axis test (static); None for all.

    Returns:
      ``(scene, missed)``: crash flags and pending impacts updated; ``missed`` counts the
      pairs that passed the pre-check without getting the full test (0 means the result is
      highway-env's).
    """
    n = scene.n
    idx = jnp.arange(n)
    k = n - 1 if partners is None else min(partners, n - 1)
    dx = scene.x[None, :] - scene.x[:, None]
    dy = scene.y[None, :] - scene.y[:, None]
    dist = jnp.sqrt(dx * dx + dy * dy)
    diag = jnp.sqrt(scene.length**2 + scene.width**2)
    near = dist <= (diag[:, None] + diag[None, :]) / 2 + scene.speed[:, None] * dt
    pairs = (idx[None, :] > idx[:, None]) & (scene.active[:, None] & scene.active[None, :])
    near = near & pairs
    ranked = jnp.where(pairs, dist, jnp.inf)
    _, part = jax.lax.top_k(-ranked, k)  # (N, k) nearest later partners
    tested = jnp.take_along_axis(near, part, axis=1)
    missed = jnp.sum(near) - jnp.sum(tested)

    poly = polygons(scene)
    c, s = jnp.cos(scene.heading), jnp.sin(scene.heading)
    disp = jnp.stack([scene.speed * c * dt, scene.speed * s * dt], axis=-1)
    sat = jax.vmap(jax.vmap(_separating_axes, (None, 0, None, 0)), (0, 0, 0, 0))
    inter, will, trans = sat(poly, poly[part], disp, disp[part])
    inter, will = inter & tested, will & tested

    rows = jnp.broadcast_to(idx[:, None], part.shape)
    dense = lambda v: jnp.zeros((n, n), v.dtype).at[rows, part].set(v)  # noqa: E731
    will_d, inter_d = dense(will), dense(inter)
    tx_d, ty_d = dense(jnp.where(will, trans[..., 0], 0)), dense(jnp.where(will, trans[..., 1], 0))
    # The last pair processed: (k, max later j) if any, else (max earlier i, k).
    later = jnp.max(jnp.where(will_d, idx[None, :], -1), axis=1)
    earlier = jnp.max(jnp.where(will_d, idx[:, None], -1), axis=0)
    j, i = jnp.maximum(later, 0), jnp.maximum(earlier, 0)
    ix = jnp.where(later >= 0, tx_d[idx, j] / 2, -tx_d[i, idx] / 2)
    iy = jnp.where(later >= 0, ty_d[idx, j] / 2, -ty_d[i, idx] / 2)
    has = (later >= 0) | (earlier >= 0)
    crashed = scene.crashed | jnp.any(inter_d, axis=1) | jnp.any(inter_d, axis=0)
    new = replace(
        scene,
        crashed=crashed,
        has_impact=has,
        impact_x=jnp.where(has, ix, 0),
        impact_y=jnp.where(has, iy, 0),
    )
    return new, missed.astype(jnp.int32)
