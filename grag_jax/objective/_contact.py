"""Contact term: contact-zone attraction and two-sided penetration, gated by the contact flag.

    L_near = sum_t c_t mean_{v in C_t} min_y |v - y|^2
    L_pen  = sum_t c_t ( mean_{v in V(H_t)} max(0, -phi_O(v))^2
                         + mean_{y in V(O_t)} max(0, -phi_H(y))^2 )
    L_contact = L_near + lambda_pen L_pen                              (metres^2)

The object surface V(O_t) is the set of posed object-Gaussian centres (the SoG samples the
asset's surface). ``min_y`` is exact over those centres (``exact_contact_distance``) or read
from the object SDF grid (``phi_O^2``, the default, cheaper). phi_O is the object's signed
distance grid (``ObjectShape``) scaled by s: ``phi_O(v) = s * sdf(R^T (v - t) / s)``. phi_H is
the hand's capsule SDF (``grag_jax.hand.hand_sdf``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._object_shape import ObjectShape, object_sdf

__all__ = ["near_distance_sq", "object_sdf_world", "penetration"]


def object_sdf_world(
    shape: ObjectShape, rotation, translation, scale, points_world: Float[ArrayLike, "P 3"]
) -> Float[Array, " P"]:
    """Signed distance (metres, positive outside) of world points to the posed object."""
    local = (jnp.asarray(points_world) - translation) @ rotation / scale
    return scale * object_sdf(shape, local)


def near_distance_sq(
    contact_vertices: Float[ArrayLike, "C 3"],
    object_points: Float[ArrayLike, "N 3"],
    centre: Float[ArrayLike, " 3"] | None = None,
) -> Float[Array, ""]:
    """``mean_v min_y |v - y|^2`` over the object points (exact).

    The nearest point is chosen from a matrix-product distance table (no gradient; relative to
    ``centre``, e.g. the object translation, so that float32 cancellation stays far below the
    distances that matter), then the squared distance to it is recomputed exactly, so the
    gradient is that of the true nearest-point distance.
    """
    v = jnp.asarray(contact_vertices)
    y = jnp.asarray(object_points)
    c = jnp.zeros(3, v.dtype) if centre is None else jnp.asarray(centre)
    vs = jax.lax.stop_gradient(v - c)
    ys = jax.lax.stop_gradient(y - c)
    d2 = jnp.sum(vs * vs, -1)[:, None] + jnp.sum(ys * ys, -1)[None, :] - 2.0 * vs @ ys.T
    nearest = jnp.argmin(d2, axis=-1)
    diff = v - y[nearest]
    return jnp.mean(jnp.sum(diff * diff, axis=-1))


def penetration(phi: Float[ArrayLike, " P"]) -> Float[Array, ""]:
    """``mean max(0, -phi)^2``."""
    return jnp.mean(jnp.maximum(-jnp.asarray(phi), 0.0) ** 2)
