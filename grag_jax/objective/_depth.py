"""Depth term: medians of rendered depth against the pointmap's, and contact coupling.

    L_depth = sum_t (z^h_t - z^pm,h_t)^2 + (z^o_t - z^pm,o_t)^2 + c_t (z^o_t - z^h_t)^2

Rendered depth without a rasteriser: the median of the camera z of the visible surface points
of each shape that project into its own mask, which is what the median of a rendered depth
map over the mask measures. Visible surface points are the object Gaussians (hand vertices)
that face the camera (outward normal against the viewing ray: back faces are hidden by the
front ones), lie in front of the camera, and, for the object, are not covered by the hand
mask. When none of them falls into the mask (the pose has drifted off it), all visible
points are used, so the term still pulls the depth. The median is that of ``jnp.median``
(mean of the two middle values for an even count); its gradient flows to the middle
element(s). A pointmap median is only used where the mask had valid depth pixels.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float

__all__ = ["depth_frame_loss", "masked_median", "rendered_median_depth"]


def masked_median(values: Float[ArrayLike, " N"], mask: Bool[ArrayLike, " N"]):
    """``(median of values[mask], count > 0)``; the median is 0 for an empty selection."""
    values = jnp.asarray(values)
    mask = jnp.asarray(mask, bool)
    n = values.shape[0]
    count = jnp.sum(mask)
    # Unselected entries sort last; a large finite stand-in keeps every product finite.
    big = jnp.asarray(jnp.finfo(values.dtype).max / 4, values.dtype)
    ordered = jnp.sort(jnp.where(mask, values, big))
    lo = jnp.clip((count - 1) // 2, 0, n - 1)
    hi = jnp.clip(count // 2, 0, n - 1)
    med = 0.5 * (ordered[lo] + ordered[hi])
    has = count > 0
    return jnp.where(has, med, 0.0), has


def rendered_median_depth(
    z: Float[ArrayLike, " N"],
    visible: Bool[ArrayLike, " N"],
    in_mask: Bool[ArrayLike, " N"],
):
    """Median depth of visible points in the mask, else of all visible points."""
    visible = jnp.asarray(visible, bool)
    sel = visible & jnp.asarray(in_mask, bool)
    sel = jnp.where(jnp.any(sel), sel, visible)
    return masked_median(z, sel)


def depth_frame_loss(
    z_object,
    has_object,
    z_hand,
    has_hand,
    pm_median: Float[ArrayLike, " 2"],
    pm_valid: Bool[ArrayLike, " 2"],
    contact,
) -> Float[Array, ""]:
    """One frame's L_depth given rendered medians (object, hand) and pointmap medians."""
    pm_median = jnp.asarray(pm_median)
    pm_valid = jnp.asarray(pm_valid, bool)
    obj = jnp.where(has_object & pm_valid[0], (z_object - pm_median[0]) ** 2, 0.0)
    hand = jnp.where(has_hand & pm_valid[1], (z_hand - pm_median[1]) ** 2, 0.0)
    couple = jnp.where(has_object & has_hand, contact * (z_object - z_hand) ** 2, 0.0)
    return obj + hand + couple
