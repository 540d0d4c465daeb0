"""Occlusion of points by a nearer surface, judged by geometry alone (no depth map, no
rasteriser).

A surface sampled by points hides its own far parts where they project under a nearer part:
a finger behind a finger, the back of the palm behind a fist. Whether a point is seen is
decided from projections and camera depths: the nearest depth of the occluding samples is
splatted into a coarse image grid whose cells are half the sample spacing seen from the
camera (a point z-buffer; a cell's 3x3 neighbourhood spans about one spacing either way, so a
densely sampled surface leaves no holes), and a point is hidden when that neighbourhood holds
a sample nearer by more than a margin. The spread of one spacing also covers a little beyond
the surface's outline, so the occluders should be sampled more densely than the points
tested (a mesh: `surface_samples`, not its vertices). Nothing here looks at measured depth,
so the test does not select points by how well they fit the data. Cost: one scatter and one
3x3 min-pool of ``grid x grid`` cells, whatever the number of points.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float

__all__ = ["occluded_by", "occluded_by_nearer"]


def occluded_by(
    uv: Float[ArrayLike, "N 2"],
    depth: Float[ArrayLike, " N"],
    occluder_uv: Float[ArrayLike, "M 2"],
    occluder_depth: Float[ArrayLike, " M"],
    occluder_valid: Bool[ArrayLike, " M"],
    spacing_px: Float[ArrayLike, ""],
    margin: float,
    grid: int = 128,
) -> Bool[Array, " N"]:
    """Which points a nearer occluding sample covers (a boolean mask; no gradient flows).

    ``spacing_px`` is the occluders' sample spacing in pixels (a mesh's sample spacing times
    the focal length over the depth); the grid's cells are half of it, or coarser where
    ``grid`` cells of that size would not span the valid occluders, anchored at their
    smallest pixel coordinates (points beyond count as seen). Point ``j`` is covered when an
    occluder in its cell or the 8 around it has depth ``< depth_j - margin`` (camera z, the
    units of ``depth``): the margin keeps a point from being hidden by its neighbours on a
    surface that slants away from the camera (a finger's radius is less than the 1 cm the
    hand uses). Non-finite depths or pixels and occluders behind the camera (depth <= 0)
    cover nothing; non-finite points are not covered either; a non-positive spacing covers
    nothing. Batch axes: vmap it.
    """
    uv = jax.lax.stop_gradient(jnp.asarray(uv))
    depth = jax.lax.stop_gradient(jnp.asarray(depth, uv.dtype))
    occ_uv = jax.lax.stop_gradient(jnp.asarray(occluder_uv, uv.dtype))
    occ_depth = jax.lax.stop_gradient(jnp.asarray(occluder_depth, uv.dtype))
    spacing_px = jax.lax.stop_gradient(jnp.asarray(spacing_px, uv.dtype))
    finite = jnp.all(jnp.isfinite(uv), axis=-1) & jnp.isfinite(depth)
    occ_finite = jnp.all(jnp.isfinite(occ_uv), axis=-1) & jnp.isfinite(occ_depth)
    valid = jnp.asarray(occluder_valid, bool) & occ_finite & (occ_depth > 0)
    usable = spacing_px > 0
    lo = jnp.min(jnp.where(valid[:, None], occ_uv, jnp.inf), axis=0)
    hi = jnp.max(jnp.where(valid[:, None], occ_uv, -jnp.inf), axis=0)
    any_valid = jnp.any(valid)
    origin = jnp.where(any_valid, lo, 0.0)
    extent = jnp.where(any_valid, jnp.max(hi - lo), 0.0)
    # Coarser cells rather than occluders off the grid: a shape larger in the image than
    # ``grid`` half-spacings is still tested everywhere (with a wider spread).
    cell = jnp.maximum(jnp.where(usable, 0.5 * spacing_px, 1.0), extent / (grid - 1))

    def cells(points, ok):
        rel = jnp.where(ok[:, None], (points - origin) / cell, -1.0)
        # Clip before the cast: far-off points must not overflow the integer cell index.
        ij = jnp.floor(jnp.clip(rel, -1.0, grid)).astype(jnp.int32)
        on_grid = ok & jnp.all((ij >= 0) & (ij < grid), axis=-1)
        return on_grid, jnp.where(on_grid, ij[:, 1] * grid + ij[:, 0], grid * grid)

    _, occ_flat = cells(occ_uv, valid)  # off grid or invalid: a spare cell
    on_grid, flat = cells(uv, finite)
    far = jnp.asarray(jnp.inf, depth.dtype)
    nearest = jnp.full(grid * grid + 1, far).at[occ_flat].min(jnp.where(valid, occ_depth, far))
    nearest = jax.lax.reduce_window(
        nearest[:-1].reshape(grid, grid), far, jax.lax.min, (3, 3), (1, 1), "SAME"
    )
    covering = nearest.reshape(-1)[jnp.clip(flat, 0, grid * grid - 1)]
    return usable & on_grid & (covering < depth - margin)


def occluded_by_nearer(
    uv: Float[ArrayLike, "N 2"],
    depth: Float[ArrayLike, " N"],
    occluders: Bool[ArrayLike, " N"],
    spacing_px: Float[ArrayLike, ""],
    margin: float,
    grid: int = 128,
) -> Bool[Array, " N"]:
    """Which points of a point set a nearer point of the same set covers: `occluded_by`
    with the set's own points (those flagged in ``occluders``) as the occluders. For points
    that overlap their neighbours (Gaussians whose radius is the spacing)."""
    return occluded_by(uv, depth, uv, depth, occluders, spacing_px, margin, grid)
