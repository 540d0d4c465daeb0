"""Object geometry the priors need beyond the SoG: outward normals and a signed distance grid.

The object SoG is a set of surface samples (centres of Gaussians of a decoded asset), with no
faces. The contact and depth priors need (a) the signed distance phi_O, positive outside, at
hand vertices and (b) which Gaussians face the camera. Both are built once per object on the
host, in object-local coordinates:

1. A regular grid around the samples (``grid_size`` voxels along the longest side, a margin of
   4 voxels); unsigned distance d(x) to the nearest sample (k-d tree).
2. A *shell* of voxels with ``d < tau`` (``tau`` = 0.75 x the 99th percentile sample spacing +
   half a voxel diagonal, then a morphological closing) separates inside from outside; voxels
   outside the shell that are connected (6-neighbourhood) to the grid border are outside, the
   remaining ones inside. This works for concave shapes (a mug's cavity is connected to the
   border through its opening).
3. Normals: PCA over each sample's 12 nearest samples, oriented along the gradient of the
   smoothed "outside" indicator (so outward even for concave shapes).
4. Inside the shell the sign comes from the nearest sample's normal, ``sign(n . (x - y))``;
   elsewhere from the flood fill. ``phi = sign * d``.

``phi`` is sampled with trilinear interpolation; points outside the grid read the clamped grid
value plus their distance to the grid box, so it stays a (conservative) distance.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import scipy.ndimage as ndi
from jaxtyping import Array, ArrayLike, Float
from scipy.spatial import cKDTree

__all__ = ["ObjectShape", "build_object_shape", "object_sdf"]


class ObjectShape(eqx.Module):
    """Signed distance grid and outward normals of an object SoG (object-local metres)."""

    sdf: Float[Array, "GX GY GZ"]
    origin: Float[Array, " 3"]
    voxel: Float[Array, ""]
    normals: Float[Array, "N 3"]


def _pca_normals(points: np.ndarray, k: int = 12) -> np.ndarray:
    k = min(k, len(points))
    _, nn = cKDTree(points).query(points, k=k)
    nb = points[np.asarray(nn).reshape(len(points), k)]
    centred = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", centred, centred)
    _, vecs = np.linalg.eigh(cov)
    return vecs[:, :, 0]


def build_object_shape(
    means: Float[ArrayLike, "N 3"], *, grid_size: int = 40, dtype=np.float32
) -> ObjectShape:
    """Build the :class:`ObjectShape` of a set of surface samples (host, NumPy/SciPy)."""
    pts = np.asarray(means, np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4:
        raise ValueError(f"object shape: expected means (N >= 4, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("object shape: means contain non-finite values")
    tree = cKDTree(pts)
    spacing = tree.query(pts, k=2)[0][:, 1]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    extent = max(float((hi - lo).max()), 1e-6)
    voxel = extent / grid_size
    margin = 4 * voxel
    lo = lo - margin
    dims = np.ceil((hi + margin - lo) / voxel).astype(int) + 1
    axes = [lo[a] + voxel * np.arange(dims[a]) for a in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    dist, nearest = tree.query(grid.reshape(-1, 3))
    dist = dist.reshape(dims)
    nearest = nearest.reshape(dims)
    tau = 0.75 * float(np.percentile(spacing, 99)) + 0.5 * np.sqrt(3.0) * voxel
    # A closing seals pinholes between samples so that the flood fill cannot leak inside.
    shell = ndi.binary_closing(dist < tau, iterations=2, border_value=0)
    labels, _ = ndi.label(~shell)
    border = np.unique(
        np.concatenate(
            [
                labels[0].ravel(),
                labels[-1].ravel(),
                labels[:, 0].ravel(),
                labels[:, -1].ravel(),
                labels[:, :, 0].ravel(),
                labels[:, :, -1].ravel(),
            ]
        )
    )
    border = border[border > 0]
    outside = np.isin(labels, border)
    # Outward orientation from the smoothed outside indicator, read at each sample.
    smooth = ndi.gaussian_filter(outside.astype(np.float64), sigma=1.5)
    grad = np.stack(np.gradient(smooth, voxel), axis=-1)
    cell = np.clip(np.round((pts - lo) / voxel).astype(int), 0, dims - 1)
    g = grad[cell[:, 0], cell[:, 1], cell[:, 2]]
    normals = _pca_normals(pts)
    centroid_dir = pts - pts.mean(axis=0)
    weak = np.linalg.norm(g, axis=-1) < 1e-9
    g[weak] = centroid_dir[weak]
    normals *= np.where(np.sum(normals * g, axis=-1) < 0, -1.0, 1.0)[:, None]
    offset = grid - pts[nearest]
    shell_sign = np.where(np.sum(offset * normals[nearest], axis=-1) >= 0, 1.0, -1.0)
    sign = np.where(shell, shell_sign, np.where(outside, 1.0, -1.0))
    return ObjectShape(
        sdf=jnp.asarray((sign * dist).astype(dtype)),
        origin=jnp.asarray(lo.astype(dtype)),
        voxel=jnp.asarray(np.asarray(voxel, dtype)),
        normals=jnp.asarray(normals.astype(dtype)),
    )


def object_sdf(
    shape: ObjectShape, points_local: Float[ArrayLike, "*batch 3"]
) -> Float[Array, "*batch"]:
    """Trilinear signed distance at object-local points (metres, positive outside).

    Per coordinate plane and with one flat-index gather per cell corner (the layout XLA's
    CPU backend runs fastest; see ``grag_jax.hand.segment_distance``).
    """
    sdf = shape.sdf
    dims = sdf.shape
    points_local = jnp.asarray(points_local)
    cells, fracs, outside = [], [], 0.0
    for axis in range(3):
        p = (points_local[..., axis] - shape.origin[axis]) / shape.voxel
        pc = jnp.clip(p, 0.0, dims[axis] - 1.0)
        outside = outside + (p - pc) ** 2
        i0 = jnp.clip(jnp.floor(pc), 0, dims[axis] - 2).astype(jnp.int32)
        cells.append(i0)
        fracs.append(pc - i0)
    # sqrt(0) has an infinite derivative; the safe branch keeps the gradient finite inside.
    has_out = outside > 0
    out_dist = jnp.where(has_out, jnp.sqrt(jnp.where(has_out, outside, 1.0)), 0.0) * shape.voxel
    flat = sdf.reshape(-1)
    base = (cells[0] * dims[1] + cells[1]) * dims[2] + cells[2]
    value = 0.0
    for corner in range(8):
        bits = ((corner >> 2) & 1, (corner >> 1) & 1, corner & 1)
        w = 1.0
        for axis in range(3):
            w = w * (fracs[axis] if bits[axis] else 1.0 - fracs[axis])
        step = (bits[0] * dims[1] + bits[1]) * dims[2] + bits[2]
        value = value + w * flat[base + step]
    return value + out_dist
