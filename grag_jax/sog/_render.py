"""Pictures of SoGs (host-side NumPy, for inspection only; the objective never rasterises).

* :func:`rasterize_image_sog`: Gaussian-weighted colour compositing of an image SoG,
  colour(u) = sum_i G_i(u) c_i / sum_i G_i(u) with G_i(u) = exp(-|u - mu_i|^2 / (2 sigma_i^2)),
  and coverage alpha(u) = min(1, sum_i G_i(u)).
* :func:`render_object_sog`: the object SoG projected under a pose, splatted far to near with
  "over" compositing and per-Gaussian alpha = opacity * G_j(u).
"""

from __future__ import annotations

import cv2
import numpy as np

from ._image import ImageSoG, QuadtreeLeaves
from ._knn import project_object_sog
from ._object import ObjectSoG

__all__ = [
    "draw_quadtree",
    "image_sog_panel",
    "rasterize_gaussians",
    "rasterize_image_sog",
    "render_object_sog",
]


def _windows(means, sigmas, height, width, truncate):
    for i in range(means.shape[0]):
        r = truncate * sigmas[i]
        u0 = max(int(np.floor(means[i, 0] - r)), 0)
        u1 = min(int(np.ceil(means[i, 0] + r)) + 1, width)
        v0 = max(int(np.floor(means[i, 1] - r)), 0)
        v1 = min(int(np.ceil(means[i, 1] + r)) + 1, height)
        if u1 <= u0 or v1 <= v0:
            continue
        du = np.arange(u0, u1) - means[i, 0]
        dv = np.arange(v0, v1) - means[i, 1]
        inv = -0.5 / (sigmas[i] * sigmas[i])
        g = np.exp(inv * dv[:, None] ** 2) * np.exp(inv * du[None, :] ** 2)
        yield i, (slice(v0, v1), slice(u0, u1)), g


def rasterize_gaussians(
    means,
    sigmas,
    colors,
    height: int,
    width: int,
    *,
    depths=None,
    opacity: float = 0.9,
    truncate: float = 3.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Rasterise isotropic 2D Gaussians to (rgb float [H, W, 3] in [0, 1], alpha [H, W]).

    Without ``depths``: Gaussian-weighted average colour (order independent). With ``depths``:
    far-to-near "over" compositing with alpha = ``opacity`` * G.
    """
    means = np.asarray(means, np.float64).reshape(-1, 2)
    sigmas = np.maximum(np.asarray(sigmas, np.float64).reshape(-1), 1e-3)
    colors = np.asarray(colors, np.float64).reshape(-1, 3)
    if depths is None:
        num = np.zeros((height, width, 3))
        den = np.zeros((height, width))
        for i, win, g in _windows(means, sigmas, height, width, truncate):
            den[win] += g
            num[win] += g[..., None] * colors[i]
        rgb = num / np.maximum(den, 1e-12)[..., None]
        return np.clip(rgb, 0.0, 1.0), np.minimum(den, 1.0)
    order = np.argsort(-np.asarray(depths, np.float64).reshape(-1), kind="stable")
    rgb = np.zeros((height, width, 3))
    alpha = np.zeros((height, width))
    colors = colors[order]
    for i, win, g in _windows(means[order], sigmas[order], height, width, truncate):
        a = opacity * g
        rgb[win] = rgb[win] * (1.0 - a[..., None]) + a[..., None] * colors[i]
        alpha[win] = alpha[win] * (1.0 - a) + a
    # Composited over black; un-premultiply so colours are those of the Gaussians.
    return np.clip(rgb / np.maximum(alpha, 1e-12)[..., None], 0.0, 1.0), alpha


def rasterize_image_sog(sog: ImageSoG, height: int, width: int, *, truncate: float = 3.0):
    """Gaussian-weighted colour image of one frame's image SoG: (rgb [H, W, 3], alpha [H, W])."""
    valid = np.asarray(sog.valid, bool)
    if valid.ndim != 1:
        raise ValueError(f"rasterize_image_sog takes one frame, got valid of shape {valid.shape}")
    return rasterize_gaussians(
        np.asarray(sog.means)[valid],
        np.asarray(sog.sigmas)[valid],
        np.asarray(sog.colors)[valid],
        height,
        width,
        truncate=truncate,
    )


def render_object_sog(
    sog: ObjectSoG,
    intrinsics,
    rotation_wc,
    translation_wc,
    object_rotation,
    object_translation,
    object_scale: float = 1.0,
    *,
    height: int,
    width: int,
    opacity: float = 0.9,
) -> tuple[np.ndarray, np.ndarray]:
    """Projected object SoG splatted into an (H, W) image: (rgb [H, W, 3], alpha [H, W])."""
    uv, sigma, z, valid = project_object_sog(
        sog,
        intrinsics,
        rotation_wc,
        translation_wc,
        object_rotation,
        object_translation,
        object_scale,
    )
    valid = np.asarray(valid)
    return rasterize_gaussians(
        np.asarray(uv)[valid],
        np.asarray(sigma)[valid],
        np.asarray(sog.colors)[valid],
        height,
        width,
        depths=np.asarray(z)[valid],
        opacity=opacity,
    )


def draw_quadtree(rgb, leaves: QuadtreeLeaves, *, color=(255, 255, 0)) -> np.ndarray:
    """The frame (uint8 RGB) with every quadtree leaf outlined."""
    out = np.ascontiguousarray(np.asarray(rgb, np.uint8).copy())
    for x0, y0, x1, y1 in np.asarray(leaves.boxes):
        cv2.rectangle(out, (int(x0), int(y0)), (int(x1) - 1, int(y1) - 1), color, 1)
    return out


def _to_uint8(rgb, alpha=None, background=0.15):
    rgb = np.asarray(rgb, np.float64)
    if alpha is not None:
        rgb = rgb * alpha[..., None] + background * (1.0 - alpha[..., None])
    return np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)


def image_sog_panel(rgb, leaves: QuadtreeLeaves, sog: ImageSoG) -> np.ndarray:
    """Side by side (uint8 RGB): frame, frame with quadtree leaves, rasterised image SoG."""
    rgb = np.asarray(rgb, np.uint8)
    h, w = rgb.shape[:2]
    raster, alpha = rasterize_image_sog(sog, h, w)
    return np.concatenate([rgb, draw_quadtree(rgb, leaves), _to_uint8(raster, alpha)], axis=1)
