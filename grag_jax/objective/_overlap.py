"""Closed-form overlaps of unnormalised 2D Gaussians and the SoG colour kernel.

An unnormalised Gaussian is ``B(u) = exp(-(u - mu)^T Sigma^-1 (u - mu) / 2)`` (peak 1). The
integral of a product of two of them over the plane is

* isotropic (Sigma = s^2 I):
  ``2 pi s_i^2 s_j^2 / (s_i^2 + s_j^2) exp(-|d|^2 / (2 (s_i^2 + s_j^2)))``
* general:  ``2 pi sqrt|S_i| sqrt|S_j| / sqrt|S_i + S_j| exp(-d^T (S_i + S_j)^-1 d / 2)``

with ``d = mu_i - mu_j`` (paper eq. 5 and supplementary eq. 14). The self overlap of an
isotropic Gaussian is ``pi s^2``.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

__all__ = [
    "anisotropic_overlap",
    "colour_kernel",
    "ewa_footprint",
    "isotropic_overlap",
    "self_overlap",
]


def colour_kernel(
    c_i: Float[ArrayLike, "*batch 3"], c_j: Float[ArrayLike, "*batch 3"], sigma_c
) -> Float[Array, "*batch"]:
    """``d(c_i, c_j) = exp(-|c_i - c_j|^2 / sigma_c^2)`` with RGB in [0, 1] (paper, supp. 10.4)."""
    diff = jnp.asarray(c_i) - jnp.asarray(c_j)
    return jnp.exp(-jnp.sum(diff * diff, axis=-1) / (sigma_c * sigma_c))


def isotropic_overlap(
    mu_i: Float[ArrayLike, "*batch 2"],
    var_i: Float[ArrayLike, "*batch"],
    mu_j: Float[ArrayLike, "*batch 2"],
    var_j: Float[ArrayLike, "*batch"],
) -> Float[Array, "*batch"]:
    """Integral of the product of two isotropic Gaussians given their variances (pixel^2)."""
    var_sum = jnp.asarray(var_i) + jnp.asarray(var_j)
    diff = jnp.asarray(mu_i) - jnp.asarray(mu_j)
    dist2 = jnp.sum(diff * diff, axis=-1)
    return 2.0 * jnp.pi * var_i * var_j / var_sum * jnp.exp(-0.5 * dist2 / var_sum)


def self_overlap(var: Float[ArrayLike, "*batch"]) -> Float[Array, "*batch"]:
    """``E_ii = pi sigma^2``: `isotropic_overlap` of a Gaussian with itself."""
    return jnp.pi * jnp.asarray(var)


def anisotropic_overlap(
    mu_i: Float[ArrayLike, "*batch 2"],
    var_i: Float[ArrayLike, "*batch"],
    mu_j: Float[ArrayLike, "*batch 2"],
    cov_j: Float[ArrayLike, "*batch 3"],
) -> Float[Array, "*batch"]:
    """Overlap of an isotropic image Gaussian (variance ``var_i``) with a general model one.

    ``cov_j = (a, b, c)`` packs the symmetric ``[[a, b], [b, c]]``. The 2x2 determinant and
    inverse are written out, so no batched linear algebra is needed.
    """
    var_i = jnp.asarray(var_i)
    a, b, c = cov_j[..., 0], cov_j[..., 1], cov_j[..., 2]
    sa, sc = a + var_i, c + var_i
    det_sum = sa * sc - b * b
    det_j = a * c - b * b
    diff = jnp.asarray(mu_i) - jnp.asarray(mu_j)
    dx, dy = diff[..., 0], diff[..., 1]
    maha = (sc * dx * dx - 2.0 * b * dx * dy + sa * dy * dy) / det_sum
    # sqrt|S_i| = var_i for the isotropic image Gaussian; det_j > 0 for a footprint of a point
    # in front of the camera, and the clamp keeps the square root's gradient finite regardless.
    root = var_i * jnp.sqrt(jnp.maximum(det_j, 1e-12)) / jnp.sqrt(det_sum)
    return 2.0 * jnp.pi * root * jnp.exp(-0.5 * maha)


def ewa_footprint(
    points_cam: Float[ArrayLike, "*batch 3"],
    fx,
    fy,
    std3d: Float[ArrayLike, "*batch"],
    z_safe: Float[ArrayLike, "*batch"],
) -> Float[Array, "*batch 3"]:
    """``Sigma_j = std^2 A A^T`` with A the 2x3 pinhole Jacobian at the camera point (supp. 10.5).

    Returns the packed ``(a, b, c)``. ``z_safe`` is the depth with points behind the camera
    replaced by a positive value, so the result stays finite (callers mask those points).
    """
    x, y = points_cam[..., 0], points_cam[..., 1]
    xz, yz = x / z_safe, y / z_safe
    s2 = (jnp.asarray(std3d) / z_safe) ** 2
    a = s2 * fx * fx * (1.0 + xz * xz)
    b = s2 * fx * fy * xz * yz
    c = s2 * fy * fy * (1.0 + yz * yz)
    return jnp.stack([a, b, c], axis=-1)
