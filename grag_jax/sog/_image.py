"""Image Sum-of-Gaussians: a colour quadtree over the object mask, one 2D Gaussian per leaf.

The quadtree is built level by level. All cells of one level are evaluated together from
integral images (mask count, RGB sum, RGB sum of squares), so the cost is a few array passes
per level rather than a Python call per cell. The rules (docs/SOG.md states them in full):

* root: the tight bounding box of the mask, padded by ``padding`` px and clipped to the image;
  depth 0;
* a cell whose valid (mask) pixel count is 0 or below ``min_valid_ratio`` of its area is dropped;
* a cell stays a leaf when it lies fully inside the mask and its colour variance is at most
  ``variance_threshold`` (a uniform interior), when it is at ``max_depth``, or when neither side
  is at least ``2 * min_cell`` px (its children would be smaller than ``min_cell``);
* otherwise it is halved along every side that is at least ``2 * min_cell`` px long (4 children,
  or 2 for an elongated cell), so cells straddling the mask boundary keep splitting.

Colour variance is the mean over the three channels of the per-channel variance of RGB in [0, 1]
over the cell's valid pixels. A leaf keeps only its mask pixels P: mean position (u = column,
v = row), mean colour, count |P| and sigma = sqrt(r_x r_y) with r_x = (u_max - u_min + 1) / 2
and r_y = (v_max - v_min + 1) / 2 the half extents of P counted in whole pixels (a single pixel
has sigma 0.5).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cv2
import equinox as eqx
import numpy as np
from jaxtyping import Array, Bool, Float, Int

__all__ = [
    "ImageSoG",
    "QuadtreeLeaves",
    "SoGOverflowError",
    "build_image_sog",
    "build_image_sogs",
    "quadtree_leaves",
]


class SoGOverflowError(RuntimeError):
    """More quadtree leaves than the fixed number of image Gaussians allows."""

    def __init__(self, num_leaves: int, max_gaussians: int, frame: int | None = None):
        self.num_leaves = num_leaves
        self.max_gaussians = max_gaussians
        self.frame = frame
        where = "" if frame is None else f"frame {frame}: "
        super().__init__(
            f"{where}image SoG has {num_leaves} quadtree leaves but max_gaussians={max_gaussians}: "
            "raise max_gaussians, or coarsen the quadtree (larger min_cell or "
            "variance_threshold, smaller max_depth), or pass on_overflow='keep_largest'"
        )


class ImageSoG(eqx.Module):
    """Fixed-size, padded image Gaussians of one frame (or a stack of frames: leading dims).

    Padding entries have ``valid = False``, zero mean, colour and count, and ``sigma = 1`` so
    that formulas dividing by sigma stay finite on them.
    """

    means: Float[Array, "*frames M 2"]
    sigmas: Float[Array, "*frames M"]
    colors: Float[Array, "*frames M 3"]
    counts: Float[Array, "*frames M"]
    valid: Bool[Array, "*frames M"]

    @property
    def max_gaussians(self) -> int:
        return int(self.valid.shape[-1])

    def num_valid(self):
        """Number of valid Gaussians (per frame for a stack)."""
        return self.valid.sum(axis=-1)


@dataclass(frozen=True)
class QuadtreeLeaves:
    """Variable-length quadtree leaves of one frame, before padding (host-side NumPy)."""

    boxes: Int[np.ndarray, "L 4"]  # x0, y0, x1, y1 in image pixels, end-exclusive
    depths: Int[np.ndarray, " L"]
    means: Float[np.ndarray, "L 2"]  # (u, v) pixels
    sigmas: Float[np.ndarray, " L"]
    colors: Float[np.ndarray, "L 3"]  # RGB in [0, 1]
    counts: Int[np.ndarray, " L"]
    variances: Float[np.ndarray, " L"]

    def __len__(self) -> int:
        return int(self.counts.shape[0])


def _no_leaves() -> QuadtreeLeaves:
    return QuadtreeLeaves(
        boxes=np.zeros((0, 4), np.int64),
        depths=np.zeros(0, np.int64),
        means=np.zeros((0, 2)),
        sigmas=np.zeros(0),
        colors=np.zeros((0, 3)),
        counts=np.zeros(0, np.int64),
        variances=np.zeros(0),
    )


def _check_inputs(rgb, mask):
    rgb = np.asarray(rgb)
    mask = np.asarray(mask)
    if rgb.ndim != 3 or rgb.shape[-1] != 3:
        raise ValueError(f"rgb must have shape (H, W, 3), got {rgb.shape}")
    if mask.shape != rgb.shape[:2]:
        raise ValueError(f"mask must have shape {rgb.shape[:2]} (H, W of rgb), got {mask.shape}")
    if rgb.dtype != np.uint8:
        if not np.issubdtype(rgb.dtype, np.floating):
            raise ValueError(f"rgb must be uint8 or float in [0, 1], got dtype {rgb.dtype}")
        # Float input is treated as [0, 1] and quantised, so both paths give identical trees.
        rgb = np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)
    return rgb, mask.astype(bool, copy=False)


def _box_sum(integral, x0, y0, x1, y1):
    return integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0]


def _occupancy(prefix, lo, hi, a0, a1, length):
    """Per-leaf occupancy along one axis: count of valid pixels in each line a in [a0, a1)
    between lo and hi on the other axis, padded to the longest leaf. ``prefix`` has shape
    (other + 1, length) and holds cumulative counts along the other axis."""
    span = int((a1 - a0).max())
    a = a0[:, None] + np.arange(span)[None, :]
    inside = a < a1[:, None]
    a_safe = np.minimum(a, length - 1)
    occ = prefix[hi[:, None], a_safe] - prefix[lo[:, None], a_safe]
    occ = np.where(inside, occ, 0)
    hit = occ > 0
    first = hit.argmax(axis=1)
    last = span - 1 - hit[:, ::-1].argmax(axis=1)
    weighted = (occ * a).sum(axis=1)
    return a0 + first, a0 + last, weighted


def quadtree_leaves(
    rgb,
    mask,
    *,
    max_depth: int = 6,
    variance_threshold: float = 0.04,
    min_cell: int = 8,
    padding: int = 2,
    min_valid_ratio: float = 1e-6,
) -> QuadtreeLeaves:
    """Quadtree leaves over the object mask of one frame (rules in the module docstring).

    ``rgb`` is (H, W, 3) uint8 (or float in [0, 1]); ``mask`` is (H, W) bool. An empty mask gives
    zero leaves.
    """
    if max_depth < 0 or min_cell < 1 or padding < 0:
        raise ValueError(
            f"need max_depth >= 0, min_cell >= 1, padding >= 0; "
            f"got {max_depth}, {min_cell}, {padding}"
        )
    rgb, mask = _check_inputs(rgb, mask)
    height, width = mask.shape
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return _no_leaves()
    cols = np.flatnonzero(mask.any(axis=0))
    bx0 = max(int(cols[0]) - padding, 0)
    bx1 = min(int(cols[-1]) + 1 + padding, width)
    by0 = max(int(rows[0]) - padding, 0)
    by1 = min(int(rows[-1]) + 1 + padding, height)
    m = np.ascontiguousarray(mask[by0:by1, bx0:bx1]).view(np.uint8)
    h, w = m.shape
    colour = np.ascontiguousarray(rgb[by0:by1, bx0:bx1]) * m[..., None]
    # Integer-valued float64 sums are exact, so leaf colours of constant regions are exact.
    i_count = cv2.integral(m, sdepth=cv2.CV_32S)
    i_sum, i_sq = cv2.integral2(colour, sdepth=cv2.CV_64F, sqdepth=cv2.CV_64F)
    m32 = m.astype(np.int32)
    col_prefix = np.zeros((h + 1, w), np.int32)  # counts in column x over rows < y
    np.cumsum(m32, axis=0, out=col_prefix[1:])
    row_prefix = np.zeros((w + 1, h), np.int32)  # counts in row y over columns < x
    np.cumsum(m32.T, axis=0, out=row_prefix[1:])

    cells = np.array([[0, 0, w, h]], np.int64)
    out_boxes, out_depths, out_counts, out_sums, out_vars = [], [], [], [], []
    for depth in range(max_depth + 1):
        if cells.shape[0] == 0:
            break
        x0, y0, x1, y1 = cells.T
        area = (x1 - x0) * (y1 - y0)
        count = _box_sum(i_count, x0, y0, x1, y1).astype(np.int64)
        keep = (count > 0) & (count >= min_valid_ratio * area)
        safe = np.maximum(count, 1)[:, None]
        s1 = _box_sum(i_sum, x0, y0, x1, y1) / 255.0
        s2 = _box_sum(i_sq, x0, y0, x1, y1) / (255.0 * 255.0)
        mean = s1 / safe
        var = np.maximum(s2 / safe - mean * mean, 0.0).mean(axis=1)
        full = count == area
        split_x = (x1 - x0) >= 2 * min_cell
        split_y = (y1 - y0) >= 2 * min_cell
        leaf = keep & (
            (full & (var <= variance_threshold)) | (depth == max_depth) | ~(split_x | split_y)
        )
        if leaf.any():
            out_boxes.append(cells[leaf])
            out_depths.append(np.full(int(leaf.sum()), depth, np.int64))
            out_counts.append(count[leaf])
            out_sums.append(s1[leaf])
            out_vars.append(var[leaf])
        split = keep & ~leaf
        if not split.any():
            break
        x0, y0, x1, y1 = cells[split].T
        xm = np.where(split_x[split], (x0 + x1) // 2, x1)
        ym = np.where(split_y[split], (y0 + y1) // 2, y1)
        children = np.stack(
            [
                np.stack([x0, y0, xm, ym], -1),
                np.stack([xm, y0, x1, ym], -1),
                np.stack([x0, ym, xm, y1], -1),
                np.stack([xm, ym, x1, y1], -1),
            ],
            axis=1,
        ).reshape(-1, 4)
        nonempty = (children[:, 2] > children[:, 0]) & (children[:, 3] > children[:, 1])
        cells = children[nonempty]

    if not out_boxes:
        return _no_leaves()
    boxes = np.concatenate(out_boxes)
    depths = np.concatenate(out_depths)
    counts = np.concatenate(out_counts)
    sums = np.concatenate(out_sums)
    variances = np.concatenate(out_vars)
    x0, y0, x1, y1 = boxes.T
    u_min = np.empty(len(boxes), np.int64)
    u_max = np.empty_like(u_min)
    v_min = np.empty_like(u_min)
    v_max = np.empty_like(u_min)
    su = np.empty(len(boxes), np.float64)
    sv = np.empty_like(su)
    # Grouped by depth so the padded per-leaf line scans stay close to the leaf sizes.
    for d in np.unique(depths):
        g = np.flatnonzero(depths == d)
        u_min[g], u_max[g], su[g] = _occupancy(col_prefix, y0[g], y1[g], x0[g], x1[g], w)
        v_min[g], v_max[g], sv[g] = _occupancy(row_prefix, x0[g], x1[g], y0[g], y1[g], h)
    means = np.stack([su / counts + bx0, sv / counts + by0], axis=-1)
    r_x = (u_max - u_min + 1) / 2.0
    r_y = (v_max - v_min + 1) / 2.0
    return QuadtreeLeaves(
        boxes=boxes + np.array([bx0, by0, bx0, by0]),
        depths=depths,
        means=means,
        sigmas=np.sqrt(r_x * r_y),
        colors=sums / counts[:, None],
        counts=counts,
        variances=variances,
    )


def _pad(leaves: QuadtreeLeaves, max_gaussians: int, on_overflow: str, dtype) -> ImageSoG:
    n = len(leaves)
    order = np.arange(n)
    if n > max_gaussians:
        if on_overflow == "raise":
            raise SoGOverflowError(n, max_gaussians)
        warnings.warn(
            f"image SoG overflow: {n} leaves, keeping the {max_gaussians} with most pixels "
            f"({n - max_gaussians} dropped)",
            RuntimeWarning,
            stacklevel=3,
        )
        order = np.sort(np.argsort(-leaves.counts, kind="stable")[:max_gaussians])
        n = max_gaussians
    means = np.zeros((max_gaussians, 2), dtype)
    sigmas = np.ones(max_gaussians, dtype)
    colors = np.zeros((max_gaussians, 3), dtype)
    counts = np.zeros(max_gaussians, dtype)
    valid = np.zeros(max_gaussians, bool)
    means[:n] = leaves.means[order]
    sigmas[:n] = leaves.sigmas[order]
    colors[:n] = leaves.colors[order]
    counts[:n] = leaves.counts[order]
    valid[:n] = True
    return ImageSoG(means=means, sigmas=sigmas, colors=colors, counts=counts, valid=valid)


def build_image_sog(
    rgb,
    mask,
    *,
    max_gaussians: int = 1024,
    max_depth: int = 6,
    variance_threshold: float = 0.04,
    min_cell: int = 8,
    padding: int = 2,
    min_valid_ratio: float = 1e-6,
    on_overflow: str = "raise",
    dtype=np.float32,
) -> tuple[ImageSoG, int]:
    """Image SoG of one frame as fixed-size padded NumPy arrays, and the number of leaves.

    When the quadtree has more than ``max_gaussians`` leaves, ``on_overflow="raise"`` (default)
    raises :class:`SoGOverflowError`; ``"keep_largest"`` keeps the ``max_gaussians`` leaves with
    the most pixels and warns. The returned leaf count is always the full count, so a caller
    can tell that an overflow happened.
    """
    if on_overflow not in ("raise", "keep_largest"):
        raise ValueError(f"on_overflow must be 'raise' or 'keep_largest', got {on_overflow!r}")
    if max_gaussians < 1:
        raise ValueError(f"max_gaussians must be >= 1, got {max_gaussians}")
    leaves = quadtree_leaves(
        rgb,
        mask,
        max_depth=max_depth,
        variance_threshold=variance_threshold,
        min_cell=min_cell,
        padding=padding,
        min_valid_ratio=min_valid_ratio,
    )
    return _pad(leaves, max_gaussians, on_overflow, dtype), len(leaves)


def build_image_sogs(rgb, mask, **kwargs) -> tuple[ImageSoG, np.ndarray]:
    """:func:`build_image_sog` over a stack of frames (T, H, W, 3) / (T, H, W): one static
    (T, M) shape for a whole window, and the per-frame leaf counts (T,)."""
    rgb = np.asarray(rgb)
    mask = np.asarray(mask)
    if rgb.ndim != 4 or mask.ndim != 3 or rgb.shape[0] != mask.shape[0]:
        raise ValueError(
            f"expected rgb (T, H, W, 3) and mask (T, H, W), got {rgb.shape} and {mask.shape}"
        )
    sogs, counts = [], []
    for t in range(rgb.shape[0]):
        try:
            sog, n = build_image_sog(rgb[t], mask[t], **kwargs)
        except SoGOverflowError as exc:
            raise SoGOverflowError(exc.num_leaves, exc.max_gaussians, frame=t) from None
        sogs.append(sog)
        counts.append(n)
    stacked = ImageSoG(
        means=np.stack([s.means for s in sogs]),
        sigmas=np.stack([s.sigmas for s in sogs]),
        colors=np.stack([s.colors for s in sogs]),
        counts=np.stack([s.counts for s in sogs]),
        valid=np.stack([s.valid for s in sogs]),
    )
    return stacked, np.asarray(counts, np.int64)
