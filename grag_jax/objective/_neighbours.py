"""Which image Gaussians each projected object Gaussian is compared with (the paper's 64-NN).

The paper lets every projected object Gaussian consider its 64 nearest image Gaussians but does
not say how the neighbour sets follow the moving pose. Exact k-NN at every evaluation costs a
dense (2000 x 1024) distance matrix and a ``top_k`` per frame, about 0.3 s for an 8-frame
window on a 2-core CPU: far too slow for 100 steps. Since the image SoG of a frame is fixed,
we precompute once per frame, on the host, a *neighbour table*: for every ``cell x cell`` pixel
block of the image, the k image Gaussians nearest to the block (distance to the square, ties
broken by distance to its centre). At every evaluation an
object Gaussian looks up the list of the block its projected centre falls in, so the sets stay
current as the pose moves, at the cost of one gather. A query is at most ``cell / sqrt(2)`` px
from the block centre, and every image Gaussian in its own block is in its list (unless the
block alone holds more than k), so only the farthest members of a 64-element set can differ
from the exact k-NN, where overlaps are small. Queries outside the image use the nearest
border block. ``knn_mode="exact"`` (``ObjectiveConfig``) recomputes the true k-NN instead.

Most of the image is far from every image Gaussian (they cover the object's mask), and the
table's k-d tree queries were most of a window's host preprocessing (about two thirds at
640 x 480). With ``margin`` the lists are computed only for the blocks within ``margin`` pixels
of the image Gaussians' bounding box; a block beyond takes the list of the nearest computed
block, the way a query outside the image takes the border block's. A point out there is at
least ``margin`` from every image Gaussian, so its overlaps are all in the Gaussians' far
tails, and the nearest computed block's list holds the image Gaussians nearest to it too.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int
from scipy.spatial import cKDTree

__all__ = ["build_neighbour_table", "lookup_neighbours"]


def build_neighbour_table(
    means: Float[ArrayLike, "M 2"],
    valid: ArrayLike,
    height: int,
    width: int,
    *,
    k: int = 64,
    cell: int = 8,
    workers: int = 1,
    margin: float | None = None,
) -> Int[np.ndarray, "GY GX k"]:
    """Host-side table of ``k`` valid image Gaussians for each ``cell`` x ``cell`` block.

    Of the ``2k`` nearest to the block's centre, those inside the block come first (by
    distance to the centre), then the nearest outside it (by distance to the block square).

    Entries beyond the number of valid Gaussians point at an invalid (padding) slot, so their
    contributions are masked by the image SoG's ``valid`` flag; with no valid Gaussian at all
    every entry is 0 (invalid too, or the only slot). ``k`` is clipped to ``M``. ``workers``
    is the k-d tree query's thread count. The order of a list is arbitrary. ``margin``
    (pixels; None: every block) limits the computed blocks to those within ``margin`` of the
    valid Gaussians' bounding box, the others copying the nearest computed block's list.
    """
    means = np.asarray(means, np.float64)
    valid = np.asarray(valid, bool)
    m = means.shape[0]
    if means.ndim != 2 or means.shape[1] != 2 or valid.shape != (m,):
        raise ValueError(
            f"neighbour table: expected means (M, 2) and valid (M,), got "
            f"{means.shape} and {valid.shape}"
        )
    if cell < 1 or k < 1:
        raise ValueError(f"neighbour table: cell and k must be >= 1, got cell={cell}, k={k}")
    if margin is not None and not margin >= 0:
        raise ValueError(f"neighbour table: margin must be >= 0 pixels or None, got {margin}")
    k = min(k, m)
    gy, gx = -(-height // cell), -(-width // cell)
    table = np.zeros((gy, gx, k), np.int32)
    idx_valid = np.flatnonzero(valid)
    if idx_valid.size == 0:
        return table
    invalid = np.flatnonzero(~valid)
    filler = int(invalid[0]) if invalid.size else 0
    pts = means[idx_valid]
    rows, cols = _computed_blocks(pts, gy, gx, cell, margin)
    cu = (np.arange(cols.start, cols.stop) + 0.5) * cell - 0.5
    cv = (np.arange(rows.start, rows.stop) + 0.5) * cell - 0.5
    centres = np.stack(np.meshgrid(cu, cv, indexing="xy"), axis=-1).reshape(-1, 2)
    kk = min(k, idx_valid.size)
    # Candidates nearest to the block centre, ranked by distance to the block itself: an image
    # Gaussian inside the block (distance 0) is never dropped for one just outside it.
    kc = min(2 * k, idx_valid.size)
    _, cand = cKDTree(pts).query(centres, k=kc, workers=workers)
    cand = np.asarray(cand).reshape(-1, kc)
    half = cell / 2.0
    # Per coordinate and in float32 (pixel distances of a few hundred): a [cells, kc, 2]
    # array reduced over its last axis costs several times more.
    dx = pts[:, 0].astype(np.float32)[cand] - centres[:, 0:1].astype(np.float32)
    dy = pts[:, 1].astype(np.float32)[cand] - centres[:, 1:2].astype(np.float32)
    to_centre = dx * dx + dy * dy
    ox = np.maximum(np.abs(dx) - half, 0.0)
    oy = np.maximum(np.abs(dy) - half, 0.0)
    to_block = ox * ox + oy * oy
    # The kk smallest by (to_block, to_centre): inside the block (to_block = 0) by distance to
    # the centre (at most cell^2 / 2), then outside by distance to the block, offset past
    # every inside key. The order within a list does not matter (the energy sums over it),
    # so a partition replaces the sort.
    key = np.where(to_block > 0, to_block + cell * cell, to_centre)
    order = np.argpartition(key, kk - 1, axis=-1)[:, :kk] if kk < kc else np.arange(kc)[None]
    nn = np.take_along_axis(cand, np.broadcast_to(order, (cand.shape[0], kk)), axis=-1)
    nn = nn.reshape(rows.stop - rows.start, cols.stop - cols.start, kk)
    # Blocks outside the computed ones take the nearest computed block's list.
    near_rows = np.clip(np.arange(gy), rows.start, rows.stop - 1) - rows.start
    near_cols = np.clip(np.arange(gx), cols.start, cols.stop - 1) - cols.start
    table[..., :kk] = idx_valid[nn[near_rows[:, None], near_cols[None, :]]]
    table[..., kk:] = filler
    return table


def _computed_blocks(pts, gy: int, gx: int, cell: int, margin) -> tuple[slice, slice]:
    """The rows and columns of blocks within ``margin`` px of the points' bounding box."""
    if margin is None:
        return slice(0, gy), slice(0, gx)
    lo = pts.min(axis=0) - margin
    hi = pts.max(axis=0) + margin
    # Block c covers pixel centres [c * cell - 0.5, (c + 1) * cell - 0.5).
    first = np.floor((lo + 0.5) / cell).astype(int)
    last = np.floor((hi + 0.5) / cell).astype(int)
    c0, r0 = np.clip(first, 0, [gx - 1, gy - 1])
    c1, r1 = np.clip(last, 0, [gx - 1, gy - 1])
    return slice(int(r0), int(r1) + 1), slice(int(c0), int(c1) + 1)


def lookup_neighbours(
    table: Int[ArrayLike, "GY GX k"], uv: Float[ArrayLike, "N 2"], cell: int
) -> Int[Array, "N k"]:
    """Neighbour lists of projected points from a table (no gradient: a discrete choice)."""
    table = jnp.asarray(table)
    gy, gx = table.shape[:2]
    uv = jax.lax.stop_gradient(jnp.asarray(uv))
    uv = jnp.where(jnp.isfinite(uv), uv, 0.0)
    col = jnp.clip(jnp.floor((uv[..., 0] + 0.5) / cell), 0, gx - 1).astype(jnp.int32)
    row = jnp.clip(jnp.floor((uv[..., 1] + 0.5) / cell), 0, gy - 1).astype(jnp.int32)
    return table[row, col]
