"""Contact term: contact-zone attraction and two-sided penetration, gated by the contact flag.

    L_near = sum_t c_t mean_{v in C_t} max(0, min_y |v - y| - m)^2
             (C_t: the closest fraction of the zone, by default its closest vertex alone;
              m: the contact margin, 1 cm by default, 0 in the paper)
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

__all__ = [
    "beyond_margin_sq",
    "closest_mean",
    "near_distance_sq",
    "object_sdf_world",
    "penetration",
]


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
    """``min_y |v - y|^2`` [C] of each contact vertex over the object points (exact).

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
    return jnp.sum(diff * diff, axis=-1)


def beyond_margin_sq(d2: Float[ArrayLike, " C"], margin) -> Float[Array, " C"]:
    """``max(0, sqrt(d2) - margin)^2``: squared distances with the first ``margin`` free.

    A hand that truly holds an object does not lie on the surface of its reconstruction: the
    asset's surface is a few millimetres off (scan and reconstruction error), the rigid
    skin model cannot flatten against it, and contact estimates hold for fingers that are a
    few millimetres away. Pulling every contact vertex onto the surface is a bias there; with
    a margin, contact pulls only a hand that is clearly apart from the object. ``margin`` is
    dynamic (0: the paper's plain squared distance). Finite with a finite gradient at
    ``d2 = 0`` (the square root is taken of a safe input).
    """
    d2 = jnp.asarray(d2)
    margin = jnp.asarray(margin, d2.dtype)
    outside = d2 > margin * margin
    distance = jnp.sqrt(jnp.where(outside, d2, 1.0))
    return jnp.where(outside, (distance - margin) ** 2, 0.0)


def closest_mean(d2: Float[ArrayLike, " C"], fraction: float) -> Float[Array, ""]:
    """Mean of the smallest ``max(1, ceil(fraction * C))`` values of ``d2`` (``fraction``
    static; 0: the smallest value alone).

    With fraction 1 this is the paper's mean over the whole contact zone, which pulls every
    zone vertex onto the surface, also those of fingers that truly do not touch (a bias at the
    truth). A fraction keeps only the part of the zone that is closest, i.e. where the hand
    touches. The threshold is found without gradient (``order_statistics``).
    """
    from ._depth import order_statistics

    d2 = jnp.asarray(d2)
    count = d2.shape[0]
    k = max(1, min(count, int(-(-fraction * count // 1))))
    if k == count:
        return jnp.mean(d2)
    threshold = d2[order_statistics(d2, jnp.asarray([k - 1]))[0]]
    keep = d2 <= jax.lax.stop_gradient(threshold)
    return jnp.sum(jnp.where(keep, d2, 0.0)) / jnp.maximum(jnp.sum(keep), 1)


def penetration(phi: Float[ArrayLike, " P"]) -> Float[Array, ""]:
    """``mean max(0, -phi)^2``."""
    return jnp.mean(jnp.maximum(-jnp.asarray(phi), 0.0) ** 2)
