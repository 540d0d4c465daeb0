"""Object Sum-of-Gaussians: a few thousand isotropic 3D Gaussians from a dense asset or a mesh.

From a 3DGS asset: optionally drop Gaussians below an opacity threshold, farthest-point sample
``num_gaussians`` of them, and give each the isotropic radius rho = gamma * mean(scales).
From a textured mesh: sample the surface densely (seeded), farthest-point sample the Gaussian
centres, colour each from the texture (or vertex / face colours) and set its scale from the
local sample spacing; the result is a :class:`GaussianCloud` that can be written as a 3DGS PLY
and then goes through exactly the same path as a SAM 3D asset.
"""

from __future__ import annotations

import equinox as eqx
import numpy as np
from jaxtyping import Array, Float, Int

from ..formats import GaussianCloud

__all__ = [
    "ObjectSoG",
    "farthest_point_sampling",
    "gaussian_cloud_from_mesh",
    "gaussian_cloud_from_object_sog",
    "object_sog_from_gaussians",
    "object_sog_from_mesh",
]


class ObjectSoG(eqx.Module):
    """Isotropic object Gaussians in the object-local frame (metres)."""

    means: Float[Array, "N 3"]
    radii: Float[Array, " N"]
    colors: Float[Array, "N 3"]

    def __check_init__(self):
        n = self.means.shape[0]
        if self.means.shape != (n, 3) or self.radii.shape != (n,) or self.colors.shape != (n, 3):
            raise ValueError(
                "ObjectSoG needs means (N, 3), radii (N,), colors (N, 3); got "
                f"{self.means.shape}, {self.radii.shape}, {self.colors.shape}"
            )

    @property
    def num_gaussians(self) -> int:
        return int(self.means.shape[0])


def farthest_point_sampling(points, num_samples: int) -> Int[np.ndarray, " S"]:
    """Indices of ``min(num_samples, N)`` points chosen by farthest-point sampling.

    Deterministic: the first pick is the point farthest from the centroid; each next pick is the
    point with the largest distance to the picked set; ties go to the lowest index. With
    ``num_samples >= N`` all indices are returned in FPS order.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[0] == 0:
        raise ValueError(f"points must have shape (N, D) with N > 0, got {pts.shape}")
    n = pts.shape[0]
    k = min(int(num_samples), n)
    if k <= 0:
        raise ValueError(f"num_samples must be >= 1, got {num_samples}")
    out = np.empty(k, np.int64)
    first = int(np.argmax(((pts - pts.mean(axis=0)) ** 2).sum(axis=1)))
    out[0] = first
    dist = ((pts - pts[first]) ** 2).sum(axis=1)
    # Column-wise updates avoid allocating an (N, D) temporary on every one of the k picks.
    cols = [np.ascontiguousarray(pts[:, d]) for d in range(pts.shape[1])]
    tmp = np.empty(n)
    acc = np.empty(n)
    for i in range(1, k):
        nxt = int(np.argmax(dist))
        out[i] = nxt
        acc.fill(0.0)
        for d, c in enumerate(cols):
            np.subtract(c, pts[nxt, d], out=tmp)
            np.multiply(tmp, tmp, out=tmp)
            acc += tmp
        np.minimum(dist, acc, out=dist)
    return out


def object_sog_from_gaussians(
    cloud: GaussianCloud,
    *,
    num_gaussians: int = 2000,
    gamma: float = 1.75,
    opacity_threshold: float | None = None,
) -> ObjectSoG:
    """Object SoG from a dense Gaussian asset: FPS to ``num_gaussians`` (all when fewer) and
    rho_j = gamma * (a_x + a_y + a_z) / 3 of the linear scales. ``opacity_threshold`` first
    keeps only Gaussians with opacity >= threshold (floaters of a splat reconstruction)."""
    means = np.asarray(cloud.means, dtype=np.float64)
    scales = np.asarray(cloud.scales, dtype=np.float64)
    colors = np.asarray(cloud.colors, dtype=np.float64)
    keep = np.arange(means.shape[0])
    if opacity_threshold is not None:
        keep = np.flatnonzero(np.asarray(cloud.opacities) >= opacity_threshold)
        if keep.size == 0:
            raise ValueError(
                f"opacity_threshold={opacity_threshold} removes all {means.shape[0]} Gaussians"
            )
    if keep.size == 0:
        raise ValueError("GaussianCloud is empty; an object SoG needs at least one Gaussian")
    pick = keep[farthest_point_sampling(means[keep], num_gaussians)]
    return ObjectSoG(
        means=means[pick].astype(np.float32),
        radii=(gamma * scales[pick].mean(axis=1)).astype(np.float32),
        colors=colors[pick].astype(np.float32),
    )


def _surface_colors(mesh, samples, face_index) -> np.ndarray:
    """RGB in [0, 1] at surface samples: texture, then vertex colours, then face colours."""
    import trimesh

    visual = mesh.visual
    if isinstance(visual, trimesh.visual.texture.TextureVisuals):
        material = visual.material
        image = getattr(material, "image", None)
        if image is None and hasattr(material, "baseColorTexture"):
            image = material.baseColorTexture
        if image is not None and visual.uv is not None and len(visual.uv) == len(mesh.vertices):
            bary = trimesh.triangles.points_to_barycentric(mesh.triangles[face_index], samples)
            uv = (visual.uv[mesh.faces[face_index]] * bary[:, :, None]).sum(axis=1)
            tex = np.asarray(image.convert("RGB"))
            th, tw = tex.shape[:2]
            # OBJ texture v runs bottom-up; wrap uv outside [0, 1] as the repeat mode does.
            px = np.clip(np.floor((uv[:, 0] % 1.0) * tw).astype(np.int64), 0, tw - 1)
            py = np.clip(np.floor((1.0 - uv[:, 1] % 1.0) * th).astype(np.int64), 0, th - 1)
            return tex[py, px].astype(np.float64) / 255.0
        visual = visual.to_color()
    kind = getattr(visual, "kind", None)
    if kind == "vertex":
        bary = trimesh.triangles.points_to_barycentric(mesh.triangles[face_index], samples)
        vc = np.asarray(visual.vertex_colors, dtype=np.float64)[:, :3] / 255.0
        return (vc[mesh.faces[face_index]] * bary[:, :, None]).sum(axis=1)
    if kind == "face":
        return np.asarray(visual.face_colors, dtype=np.float64)[face_index, :3] / 255.0
    return np.full((samples.shape[0], 3), 0.5)


def gaussian_cloud_from_mesh(
    mesh,
    *,
    num_gaussians: int = 10000,
    oversample: int = 8,
    opacity: float = 0.99,
    seed: int = 0,
) -> GaussianCloud:
    """A Gaussian asset from a (textured) triangle mesh, for writing as a 3DGS PLY.

    ``num_gaussians * oversample`` area-uniform surface samples (seeded, so deterministic) are
    reduced by farthest-point sampling to ``num_gaussians`` evenly spaced centres. Each gets the
    texture colour at its surface point, the given opacity, an identity rotation and an
    isotropic scale of half the mean distance to its 3 nearest centres (about half the local
    spacing, so neighbouring Gaussians overlap at one standard deviation).
    """
    import trimesh
    from scipy.spatial import cKDTree

    if isinstance(mesh, trimesh.Scene):
        mesh = mesh.to_geometry()
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"need a trimesh.Trimesh with faces, got {type(mesh).__name__}")
    if num_gaussians < 4:
        raise ValueError(f"num_gaussians must be >= 4, got {num_gaussians}")
    rng = np.random.default_rng(seed)
    samples, face_index = trimesh.sample.sample_surface(
        mesh, num_gaussians * max(int(oversample), 1), seed=rng
    )
    pick = farthest_point_sampling(samples, num_gaussians)
    centres = np.asarray(samples[pick], dtype=np.float64)
    colors = _surface_colors(mesh, centres, np.asarray(face_index)[pick])
    n = centres.shape[0]
    k = min(3, n - 1)
    dist, _ = cKDTree(centres).query(centres, k=k + 1)
    spacing = np.asarray(dist)[:, 1:].mean(axis=1)
    # Coincident samples (degenerate faces) would give zero scale; use the median instead.
    spacing = np.where(spacing > 0, spacing, np.median(spacing[spacing > 0]))
    scale = 0.5 * spacing
    rot = np.zeros((n, 4))
    rot[:, 0] = 1.0
    return GaussianCloud(
        means=centres.astype(np.float32),
        colors=np.clip(colors, 0.0, 1.0).astype(np.float32),
        opacities=np.full(n, opacity, np.float32),
        scales=np.repeat(scale[:, None], 3, axis=1).astype(np.float32),
        rotations=rot.astype(np.float32),
    )


def object_sog_from_mesh(
    mesh, *, num_gaussians: int = 2000, gamma: float = 1.75, seed: int = 0
) -> ObjectSoG:
    """Object SoG of a mesh: :func:`gaussian_cloud_from_mesh` with ``num_gaussians`` centres,
    then :func:`object_sog_from_gaussians` (so rho = gamma * half the local spacing)."""
    cloud = gaussian_cloud_from_mesh(mesh, num_gaussians=num_gaussians, seed=seed)
    return object_sog_from_gaussians(cloud, num_gaussians=num_gaussians, gamma=gamma)


def gaussian_cloud_from_object_sog(
    sog: ObjectSoG, *, gamma: float = 1.75, opacity: float = 0.99
) -> GaussianCloud:
    """An object SoG as isotropic 3DGS Gaussians with scale rho / gamma, so that
    ``object_sog_from_gaussians(gaussian_cloud_from_object_sog(s))`` gives ``s`` back."""
    means = np.asarray(sog.means, dtype=np.float32)
    n = means.shape[0]
    scale = np.asarray(sog.radii, dtype=np.float64) / gamma
    rot = np.zeros((n, 4), np.float32)
    rot[:, 0] = 1.0
    return GaussianCloud(
        means=means,
        colors=np.asarray(sog.colors, dtype=np.float32),
        opacities=np.full(n, opacity, np.float32),
        scales=np.repeat(scale[:, None], 3, axis=1).astype(np.float32),
        rotations=rot,
    )
