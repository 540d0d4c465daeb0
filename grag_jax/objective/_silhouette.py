"""Silhouette term: |Phi^x| of the mask's signed distance transform on the rendered boundary.

    L_sil = sum_t sum_{x in {o, h}} mean_{u in B^x_t} |Phi^x_t(u)|

``Phi`` is precomputed per frame (OpenCV, pixels, negative inside) and read bilinearly at the
projected boundary points, so the gradient is the SDT's gradient at those points.

Boundaries without a rasteriser:

* hand: the MANO silhouette vertices (``grag_jax.hand.silhouette_weights``, the contour
  generator seen from the camera) that also lie on the outline of the projected vertex
  footprint (the grid test below), which drops inner contours such as a finger over the palm;
* object: the projected object Gaussians on the contour of the projected footprint. Their
  centres are binned into a ``G x G`` occupancy grid over the footprint's bounding box (square
  cells, one-cell margin); a 3x3 closing fills pinholes between samples, and the Gaussians in
  occupied cells that touch an empty cell of the closed footprint are the contour. The
  selection is a discrete choice (no gradient); it is recomputed at every evaluation.

Only visible boundary points count: in front of the camera, inside the image, and (with the
visibility gate) not covered by the *other* mask: a hand contour vertex projecting into the
object mask lies behind the object, an object contour Gaussian in the hand mask behind the hand.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float

from ._sampling import sample_bilinear

__all__ = ["boundary_mean_abs", "object_contour"]


def _neighbourhood(occ: Array, reduce) -> Array:
    # 3x3 neighbourhood with everything outside the grid empty (False).
    p = jnp.pad(occ, 1)
    h, w = occ.shape
    out = occ
    for dy in range(3):
        for dx in range(3):
            out = reduce(out, p[dy : dy + h, dx : dx + w])
    return out


def _dilate(occ: Array) -> Array:
    return _neighbourhood(occ, jnp.logical_or)


def _erode(occ: Array) -> Array:
    return _neighbourhood(occ, jnp.logical_and)


def object_contour(
    uv: Float[ArrayLike, "N 2"], ok: Bool[ArrayLike, " N"], grid: int = 24
) -> Bool[Array, " N"]:
    """Which points lie on the contour of the projected footprint of the ``ok`` points."""
    uv = jax.lax.stop_gradient(jnp.asarray(uv))
    ok = jnp.asarray(ok, bool)
    any_ok = jnp.any(ok)
    big = jnp.asarray(1e30, uv.dtype)
    lo = jnp.min(jnp.where(ok[:, None], uv, big), axis=0)
    hi = jnp.max(jnp.where(ok[:, None], uv, -big), axis=0)
    lo = jnp.where(any_ok, lo, 0.0)
    hi = jnp.where(any_ok, hi, 1.0)
    # The extreme points land at cell coordinates 1.5 and grid - 1.5: mid-cell, never on a
    # cell edge (where rounding would flip them between cells), with an empty margin cell.
    cell = jnp.maximum(jnp.max(hi - lo) / (grid - 3), 1e-6)
    centre = 0.5 * (lo + hi)
    ij = jnp.floor((uv - centre) / cell + grid / 2).astype(jnp.int32)
    ij = jnp.clip(ij, 0, grid - 1)
    occ = jnp.zeros((grid, grid), bool).at[ij[:, 1], ij[:, 0]].max(ok)
    closed = _erode(_dilate(occ))
    boundary = closed & ~_erode(closed)
    return ok & boundary[ij[:, 1], ij[:, 0]]


def boundary_mean_abs(
    sdt: Float[ArrayLike, "H W"],
    uv: Float[ArrayLike, "N 2"],
    weights: Float[ArrayLike, " N"],
) -> Float[Array, ""]:
    """``sum_n w_n |Phi(uv_n)| / sum_n w_n`` (0 when no point has weight)."""
    weights = jnp.asarray(weights)
    phi = sample_bilinear(sdt, uv)
    # |x| has a kink at 0; sqrt(x^2 + eps^2) - eps is smooth and equal to |x| to 1e-3 px.
    abs_phi = jnp.sqrt(phi * phi + 1e-6) - 1e-3
    total = jnp.sum(weights)
    return jnp.where(total > 0, jnp.sum(weights * abs_phi) / jnp.maximum(total, 1e-12), 0.0)
