"""The object's Gaussian asset in the two forms the viewers draw: covariances and splat meshes.

The browser viewer hands viser each Gaussian's centre and 3x3 covariance; the overlay video has
only a triangle rasteriser, so there every Gaussian becomes a small octahedron spanning
``extent`` standard deviations along its principal axes, coloured through a one-row texture
(one texel per Gaussian), which the rasteriser's texture lookup reads back exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "SplatAsset",
    "matrix_to_quat_wxyz",
    "most_opaque",
    "quat_wxyz_to_matrix",
    "splat_asset",
]

# Octahedron around the origin: one vertex on each side of each principal axis.
_OCTA_VERTS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float64
)
_OCTA_FACES = np.array(
    [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]],
    np.int64,
)


def quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices [..., 3, 3] of unit (w, x, y, z) quaternions [..., 4]."""
    q = np.asarray(q, np.float64)
    q = q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), 1e-12)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def matrix_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """(w, x, y, z) unit quaternion [4] of one rotation matrix [3, 3] (Shepperd's method)."""
    R = np.asarray(R, np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-12))
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q)
    return q / np.linalg.norm(q) * (1.0 if q[0] >= 0 else -1.0)


@dataclass(frozen=True)
class SplatAsset:
    """An object's Gaussians in object-local coordinates, ready to draw.

    Attributes:
        centers: [G, 3] means (metres, object-local).
        covariances: [G, 3, 3] covariances R diag(scale^2) R^T.
        colors: [G, 3] RGB in [0, 1].
        opacities: [G] in [0, 1].
        axes: [G, 3, 3] principal half-axes (columns: rotation times scale).
    """

    centers: np.ndarray
    covariances: np.ndarray
    colors: np.ndarray
    opacities: np.ndarray
    axes: np.ndarray

    @property
    def num_splats(self) -> int:
        return int(self.centers.shape[0])

    def mesh(
        self, scale: float, R: np.ndarray, t: np.ndarray, *, extent: float = 2.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """World octahedra of the splats posed by ``X = scale * R @ x + t``.

        Returns (vertices [6G, 3], faces [8G, 3], uv [6G, 2], texture [1, G + 1, 3] uint8): each
        splat's six vertices point at its own texel, so the rasteriser colours it flat.
        """
        g = self.num_splats
        local = self.centers[:, None] + extent * np.einsum("gij,vj->gvi", self.axes, _OCTA_VERTS)
        verts = scale * local.reshape(-1, 3) @ np.asarray(R).T + np.asarray(t)
        faces = (_OCTA_FACES[None] + 6 * np.arange(g)[:, None, None]).reshape(-1, 3)
        # Texel g sits at u = g / G of a (G + 1)-wide texture: the lookup x = u * G lands on it
        # (or a hair below, blending in nothing but the same texel's neighbour weight ~0).
        u = np.repeat(np.arange(g) / g, 6)
        uv = np.stack([u, np.zeros_like(u)], axis=1)
        colors = np.concatenate([self.colors, self.colors[-1:]], axis=0)
        texture = (np.clip(colors, 0, 1) * 255 + 0.5).astype(np.uint8)[None]
        return verts, faces, uv, texture


def most_opaque(opacities: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    """Sorted indices of the ``count`` most opaque Gaussians; ties are broken at random (seeded)
    so that an asset of equal opacities is thinned evenly, not cut off at one end."""
    opacities = np.asarray(opacities)
    if len(opacities) <= count:
        return np.arange(len(opacities))
    order = np.random.default_rng(seed).permutation(len(opacities))
    order = order[np.argsort(-opacities[order], kind="stable")]
    return np.sort(order[:count])


def splat_asset(cloud, *, max_splats: int | None = None, min_opacity: float = 0.05) -> SplatAsset:
    """A `SplatAsset` from a `GaussianCloud` (e.g. ``read_gaussian_ply``).

    Nearly transparent Gaussians (opacity below ``min_opacity``) are dropped; with
    ``max_splats`` the most opaque ones are kept, so a large asset stays cheap to draw.
    """
    means = np.asarray(cloud.means, np.float64)
    opac = np.asarray(cloud.opacities, np.float64)
    keep = np.nonzero(opac >= min_opacity)[0]
    if len(keep) == 0:
        keep = np.arange(len(means))
    if max_splats is not None and len(keep) > max_splats:
        keep = keep[most_opaque(opac[keep], max_splats)]
    rot = quat_wxyz_to_matrix(np.asarray(cloud.rotations)[keep])
    scales = np.asarray(cloud.scales, np.float64)[keep]
    axes = rot * scales[:, None, :]
    return SplatAsset(
        centers=means[keep],
        covariances=axes @ np.swapaxes(axes, -1, -2),
        colors=np.clip(np.asarray(cloud.colors, np.float64)[keep], 0.0, 1.0),
        opacities=opac[keep],
        axes=axes,
    )
