"""Occlusion of a point set by itself, judged by geometry alone (no depth map, no rasteriser).

A surface sampled by points hides its own far parts where they project under a nearer part:
a finger behind a finger, the back of the palm behind a fist. Whether a point is seen is
decided from the points' own projections and camera depths: the nearest depth of the set is
splatted into a coarse image grid whose cells are half the sample spacing seen from the
camera (a point z-buffer; a cell's 3x3 neighbourhood spans about one spacing either way, so a
densely sampled surface leaves no holes), and a point is hidden when that neighbourhood holds
a point nearer by more than a margin. Nothing here looks at measured depth, so the test does
not select points by how well they fit the data. Cost: one scatter and one 3x3 min-pool of
``grid x grid`` cells, whatever the number of points.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float

__all__ = ["occluded_by_nearer"]


def occluded_by_nearer(
    uv: Float[ArrayLike, "N 2"],
    depth: Float[ArrayLike, " N"],
    occluders: Bool[ArrayLike, " N"],
    spacing_px: Float[ArrayLike, ""],
    margin: float,
    grid: int = 128,
) -> Bool[Array, " N"]:
    """Which points a nearer occluder covers (a boolean mask; no gradient flows).

    ``spacing_px`` is the sample spacing in pixels (the mesh's mean edge length times the
    focal length over the depth); the grid's cells are half of it, anchored at the
    occluders' smallest pixel coordinates, ``grid`` cells per side (points beyond count as
    seen). Point ``j`` is covered when an occluder in its cell or the 8 around it has depth
    ``< depth_j - margin`` (camera z, the units of ``depth``): the margin keeps a point from
    being hidden by its neighbours on a surface that slants away from the camera (a finger's
    radius is less than the 1 cm the hand uses). Non-finite depths or pixels and points behind
    the camera (depth <= 0) cover nothing; non-finite ones are not covered either; a
    non-positive spacing covers nothing. Batch axes: vmap it.
    """
    uv = jax.lax.stop_gradient(jnp.asarray(uv))
    depth = jax.lax.stop_gradient(jnp.asarray(depth, uv.dtype))
    spacing_px = jax.lax.stop_gradient(jnp.asarray(spacing_px, uv.dtype))
    finite = jnp.all(jnp.isfinite(uv), axis=-1) & jnp.isfinite(depth)
    occluders = jnp.asarray(occluders, bool) & finite & (depth > 0)
    usable = spacing_px > 0
    cell = jnp.where(usable, 0.5 * spacing_px, 1.0)
    origin = jnp.min(jnp.where(occluders[:, None], uv, jnp.inf), axis=0)
    origin = jnp.where(jnp.isfinite(origin), origin, 0.0)
    rel = jnp.where(finite[:, None], (uv - origin) / cell, -1.0)
    # Clip before the cast: far-off points must not overflow the integer cell index.
    ij = jnp.floor(jnp.clip(rel, -1.0, grid)).astype(jnp.int32)
    on_grid = finite & jnp.all((ij >= 0) & (ij < grid), axis=-1)
    flat = jnp.where(on_grid, ij[:, 1] * grid + ij[:, 0], grid * grid)  # off grid: a spare cell
    far = jnp.asarray(jnp.inf, depth.dtype)
    nearest = jnp.full(grid * grid + 1, far).at[flat].min(jnp.where(occluders, depth, far))
    nearest = jax.lax.reduce_window(
        nearest[:-1].reshape(grid, grid), far, jax.lax.min, (3, 3), (1, 1), "SAME"
    )
    covering = nearest.reshape(-1)[jnp.clip(flat, 0, grid * grid - 1)]
    return usable & on_grid & (covering < depth - margin)
