"""Rigid and similarity transforms as (R, t) pairs acting on row-vector point arrays."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float


def transform_points(
    rotation: Float[ArrayLike, "*batch 3 3"],
    translation: Float[ArrayLike, "*batch 3"],
    points: Float[ArrayLike, "*batch n 3"],
) -> Float[Array, "*batch n 3"]:
    """``x -> R x + t`` for every point (points on the second-to-last axis).

    Written as three broadcast multiply-adds rather than a ``[n, 3] x [3, 3]`` product:
    XLA's CPU backend hands such thin products to a matrix library whose call overhead
    exceeds the arithmetic, while the elementwise form fuses with its neighbours.
    """
    rt = jnp.swapaxes(jnp.asarray(rotation), -1, -2)[..., None, :, :]  # rows of R^T
    points = jnp.asarray(points)
    out = jnp.asarray(translation)[..., None, :]
    for j in range(3):
        out = out + points[..., j : j + 1] * rt[..., j, :]
    return out


def compose_rigid(
    r1: Float[ArrayLike, "*batch 3 3"],
    t1: Float[ArrayLike, "*batch 3"],
    r2: Float[ArrayLike, "*batch 3 3"],
    t2: Float[ArrayLike, "*batch 3"],
) -> tuple[Float[Array, "*batch 3 3"], Float[Array, "*batch 3"]]:
    """The transform ``T1 o T2`` (apply T2 first): ``(R1 R2, R1 t2 + t1)``."""
    r1 = jnp.asarray(r1)
    rotation = r1 @ jnp.asarray(r2)
    translation = jnp.einsum("...ij,...j->...i", r1, jnp.asarray(t2)) + jnp.asarray(t1)
    return rotation, translation


def invert_rigid(
    rotation: Float[ArrayLike, "*batch 3 3"], translation: Float[ArrayLike, "*batch 3"]
) -> tuple[Float[Array, "*batch 3 3"], Float[Array, "*batch 3"]]:
    """Inverse of a rigid transform: ``(R^T, -R^T t)``."""
    rt = jnp.swapaxes(jnp.asarray(rotation), -1, -2)
    return rt, -jnp.einsum("...ij,...j->...i", rt, jnp.asarray(translation))


def to_homogeneous(
    rotation: Float[ArrayLike, "*batch 3 3"], translation: Float[ArrayLike, "*batch 3"]
) -> Float[Array, "*batch 4 4"]:
    """Pack (R, t) into a 4x4 matrix."""
    rotation = jnp.asarray(rotation)
    translation = jnp.asarray(translation)
    top = jnp.concatenate([rotation, translation[..., :, None]], axis=-1)
    bottom = jnp.broadcast_to(
        jnp.array([0.0, 0.0, 0.0, 1.0], dtype=top.dtype), top.shape[:-2] + (1, 4)
    )
    return jnp.concatenate([top, bottom], axis=-2)
