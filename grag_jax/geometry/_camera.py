"""Pinhole cameras in the OpenCV convention.

Camera frame: x right, y down, z forward, metres. Pixel (u, v) = (column, row), pixel centres
at integer coordinates. ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``; extrinsics are
world-to-camera, ``X_cam = R_wc X_world + t_wc``.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float

from ._rigid import transform_points

#: Points with camera depth below this (metres) are "behind the camera": masked, not divided by.
MIN_DEPTH = 1e-6


def make_intrinsics(fx: float, fy: float, cx: float, cy: float) -> Float[Array, "3 3"]:
    """The 3x3 intrinsic matrix from focal lengths and principal point (pixels)."""
    return jnp.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def mean_focal(intrinsics: Float[ArrayLike, "*batch 3 3"]) -> Float[Array, "*batch"]:
    """``f_bar = (fx + fy) / 2``, the isotropic focal length used for Gaussian footprints."""
    intrinsics = jnp.asarray(intrinsics)
    return 0.5 * (intrinsics[..., 0, 0] + intrinsics[..., 1, 1])


def projected_radius(
    intrinsics: Float[ArrayLike, "*batch 3 3"],
    radius: Float[ArrayLike, "*batch n"],
    z: Float[ArrayLike, "*batch n"],
    valid: Bool[ArrayLike, "*batch n"],
) -> Float[Array, "*batch n"]:
    """Image radius (pixels) of a sphere of ``radius`` at camera depth ``z``: ``f_bar r / z``.

    The isotropic footprint of a 3D Gaussian (paper eq. 3). Invalid points (behind the
    camera, see `project_camera_points`) are measured at depth 1, finite and masked later.
    """
    z = jnp.asarray(z)
    safe_z = jnp.where(jnp.asarray(valid), z, 1.0)
    return mean_focal(intrinsics)[..., None] * jnp.asarray(radius) / safe_z


def project_camera_points(
    intrinsics: Float[ArrayLike, "*batch 3 3"],
    points_cam: Float[ArrayLike, "*batch n 3"],
    min_depth: float = MIN_DEPTH,
) -> tuple[Float[Array, "*batch n 2"], Float[Array, "*batch n"], Bool[Array, "*batch n"]]:
    """Project camera-frame points to pixels.

    Returns ``(uv, z, valid)``. Points with ``z <= min_depth`` are invalid; their uv is computed
    with a safe depth so it (and its gradient) stays finite, and callers must mask them.
    """
    intrinsics = jnp.asarray(intrinsics)
    points_cam = jnp.asarray(points_cam)
    z = points_cam[..., 2]
    valid = z > min_depth
    safe_z = jnp.where(valid, z, 1.0)
    x = points_cam[..., 0] / safe_z
    y = points_cam[..., 1] / safe_z
    fx = intrinsics[..., 0, 0][..., None]
    fy = intrinsics[..., 1, 1][..., None]
    cx = intrinsics[..., 0, 2][..., None]
    cy = intrinsics[..., 1, 2][..., None]
    skew = intrinsics[..., 0, 1][..., None]
    u = fx * x + skew * y + cx
    v = fy * y + cy
    return jnp.stack([u, v], axis=-1), z, valid


def project_points(
    intrinsics: Float[ArrayLike, "*batch 3 3"],
    rotation_wc: Float[ArrayLike, "*batch 3 3"],
    translation_wc: Float[ArrayLike, "*batch 3"],
    points_world: Float[ArrayLike, "*batch n 3"],
    min_depth: float = MIN_DEPTH,
) -> tuple[Float[Array, "*batch n 2"], Float[Array, "*batch n"], Bool[Array, "*batch n"]]:
    """World points to pixels through world-to-camera extrinsics; see `project_camera_points`."""
    points_cam = transform_points(rotation_wc, translation_wc, points_world)
    return project_camera_points(intrinsics, points_cam, min_depth)


def backproject(
    intrinsics: Float[ArrayLike, "*batch 3 3"],
    uv: Float[ArrayLike, "*batch n 2"],
    depth: Float[ArrayLike, "*batch n"],
) -> Float[Array, "*batch n 3"]:
    """Pixels with z-depth to camera-frame points: ``depth * K^-1 [u, v, 1]``."""
    intrinsics = jnp.asarray(intrinsics)
    uv = jnp.asarray(uv)
    depth = jnp.asarray(depth)
    fx = intrinsics[..., 0, 0][..., None]
    fy = intrinsics[..., 1, 1][..., None]
    cx = intrinsics[..., 0, 2][..., None]
    cy = intrinsics[..., 1, 2][..., None]
    skew = intrinsics[..., 0, 1][..., None]
    y = (uv[..., 1] - cy) / fy
    x = (uv[..., 0] - cx - skew * y) / fx
    return jnp.stack([x * depth, y * depth, depth], axis=-1)
