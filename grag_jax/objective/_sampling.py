"""Reading per-pixel maps at continuous image positions (u = column, v = row)."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float

__all__ = ["in_image", "pixel_lookup", "sample_bilinear"]


def in_image(uv: Float[ArrayLike, "*batch 2"], height: int, width: int) -> Bool[Array, "*batch"]:
    """Whether ``round(uv)`` is a pixel of an ``height x width`` image."""
    uv = jnp.asarray(uv)
    r = jnp.round(uv)
    return (
        (r[..., 0] >= 0) & (r[..., 0] <= width - 1) & (r[..., 1] >= 0) & (r[..., 1] <= height - 1)
    )


def pixel_lookup(image: ArrayLike, uv: Float[ArrayLike, "*batch 2"]) -> Array:
    """``image[round(v), round(u)]`` with the position clamped into the image (no gradient)."""
    image = jnp.asarray(image)
    h, w = image.shape[:2]
    r = jnp.round(jnp.asarray(uv)).astype(jnp.int32)
    col = jnp.clip(r[..., 0], 0, w - 1)
    row = jnp.clip(r[..., 1], 0, h - 1)
    return image[row, col]


def sample_bilinear(
    image: Float[ArrayLike, "H W"], uv: Float[ArrayLike, "*batch 2"]
) -> Float[Array, "*batch"]:
    """Bilinear interpolation of a 2D map; positions are clamped to the pixel-centre grid.

    Differentiable in ``uv`` (piecewise linear, continuous) and in the map values. Positions
    outside the image read the nearest border value; callers that care mask them.
    """
    image = jnp.asarray(image)
    uv = jnp.asarray(uv)
    h, w = image.shape
    u = jnp.clip(uv[..., 0], 0.0, w - 1.0)
    v = jnp.clip(uv[..., 1], 0.0, h - 1.0)
    # floor of a clamped value, kept one short of the far edge so x0 + 1 stays in bounds.
    x0 = jnp.clip(jnp.floor(u), 0, max(w - 2, 0)).astype(jnp.int32)
    y0 = jnp.clip(jnp.floor(v), 0, max(h - 2, 0)).astype(jnp.int32)
    x1 = jnp.minimum(x0 + 1, w - 1)
    y1 = jnp.minimum(y0 + 1, h - 1)
    fu = u - x0
    fv = v - y0
    top = image[y0, x0] * (1.0 - fu) + image[y0, x1] * fu
    bottom = image[y1, x0] * (1.0 - fu) + image[y1, x1] * fu
    return top * (1.0 - fv) + bottom * fv
