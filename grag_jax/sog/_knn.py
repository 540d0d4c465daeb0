"""Association of projected object Gaussians with their nearest image Gaussians (JAX)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ..geometry import project_points, projected_radius, transform_points
from ._object import ObjectSoG

__all__ = ["knn_image_gaussians", "project_object_sog"]


def knn_image_gaussians(
    query_uv: Float[ArrayLike, "N 2"],
    image_means: Float[ArrayLike, "M 2"],
    image_valid: Bool[ArrayLike, " M"],
    k: int = 64,
    query_valid: Bool[ArrayLike, " N"] | None = None,
) -> tuple[Int[Array, "N k"], Bool[Array, "N k"]]:
    """The ``k`` nearest valid image Gaussians of every query point, nearest first.

    Squared pixel distances (N, M) with invalid image Gaussians at +inf go through
    ``lax.top_k``. A slot is invalid when fewer than ``k`` valid image Gaussians exist (also when
    ``k > M``: the arrays are padded, not an error) or when the query itself is invalid; its
    index is 0 so that gathers stay in bounds, and the caller must mask it out with the returned
    validity. Selection is a discrete choice: it is computed under ``stop_gradient`` so no
    gradient flows through it, and gathering with the indices is differentiable in the gathered
    values as usual. Non-finite query coordinates are treated as invalid queries.
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    q = jax.lax.stop_gradient(jnp.asarray(query_uv))
    mu = jax.lax.stop_gradient(jnp.asarray(image_means))
    valid = jnp.asarray(image_valid, dtype=bool)
    m = mu.shape[0]
    if m < k:
        mu = jnp.concatenate([mu, jnp.zeros((k - m, 2), mu.dtype)], axis=0)
        valid = jnp.concatenate([valid, jnp.zeros((k - m,), bool)])
    q_ok = jnp.all(jnp.isfinite(q), axis=-1)
    if query_valid is not None:
        q_ok = q_ok & jnp.asarray(query_valid, dtype=bool)
    q = jnp.where(q_ok[:, None], q, 0.0)
    mu_ok = valid & jnp.all(jnp.isfinite(mu), axis=-1)
    mu = jnp.where(mu_ok[:, None], mu, 0.0)
    # Explicit differences rather than |q|^2 - 2 q.mu + |mu|^2: at pixel magnitudes (~1e3) the
    # expansion loses ~0.1 px^2 to cancellation in float32 and can reorder close neighbours.
    diff = q[:, None, :] - mu[None, :, :]
    d2 = jnp.sum(diff * diff, axis=-1)
    d2 = jnp.where(mu_ok[None, :], d2, jnp.inf)
    neg, idx = jax.lax.top_k(-d2, k)
    ok = jnp.isfinite(neg) & q_ok[:, None]
    idx = jnp.where(ok, idx, 0).astype(jnp.int32)
    return idx, ok


def project_object_sog(
    sog: ObjectSoG,
    intrinsics: Float[ArrayLike, "3 3"],
    rotation_wc: Float[ArrayLike, "3 3"],
    translation_wc: Float[ArrayLike, " 3"],
    object_rotation: Float[ArrayLike, "3 3"],
    object_translation: Float[ArrayLike, " 3"],
    object_scale: Float[ArrayLike, ""] = 1.0,
) -> tuple[Float[Array, "N 2"], Float[Array, " N"], Float[Array, " N"], Bool[Array, " N"]]:
    """Project the object SoG: mu2D = Pi(s R x + t), sigma2D = f_bar s rho / z.

    Returns (uv, sigma, z, valid); points behind the camera have valid False, finite uv and a
    finite sigma (computed on the clamped depth), so the result is safe to differentiate.
    """
    means = jnp.asarray(sog.means)
    world = transform_points(object_rotation, object_translation, object_scale * means)
    uv, z, valid = project_points(intrinsics, rotation_wc, translation_wc, world)
    sigma = projected_radius(intrinsics, object_scale * jnp.asarray(sog.radii), z, valid)
    return uv, sigma, z, valid
