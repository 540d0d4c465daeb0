"""Triangle meshes: area-weighted vertex normals, on the host or inside a traced program."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float, Int

__all__ = ["mean_edge_length", "vertex_normals"]


def vertex_normals(
    vertices: Float[ArrayLike, "V 3"], faces: Int[ArrayLike, "F 3"]
) -> Float[ArrayLike, "V 3"]:
    """Unit vertex normals, each the area-weighted sum of its faces' normals (outward for
    outward-wound faces); zero at a vertex no face uses.

    NumPy (or list) vertices give a float64 NumPy result: host meshes (rigging, the synthetic
    renderer) keep double precision whatever JAX's dtype setting. JAX vertices, traced or
    not, give a JAX result of their dtype, differentiable everywhere: the length is taken
    through a safe square root, so an unused vertex (zero sum) has zero normal and zero
    gradient instead of NaN.
    """
    if isinstance(vertices, jax.Array):
        f = jnp.asarray(faces)
        v = vertices
        face_normals = jnp.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        summed = jnp.zeros_like(v).at[f.reshape(-1)].add(jnp.repeat(face_normals, 3, axis=0))
        sq = jnp.sum(summed * summed, axis=-1, keepdims=True)
        used = sq > 0
        return jnp.where(used, summed * jax.lax.rsqrt(jnp.where(used, sq, 1.0)), 0.0)
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    face_normals = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    summed = np.zeros_like(v)
    for k in range(3):
        np.add.at(summed, f[:, k], face_normals)
    norm = np.linalg.norm(summed, axis=1, keepdims=True)
    return np.where(norm > 0, summed / np.maximum(norm, 1e-300), 0.0)


def mean_edge_length(
    vertices: Float[ArrayLike, "*batch V 3"], faces: Int[ArrayLike, "F 3"]
) -> Float[ArrayLike, "*batch"]:
    """Mean length of the faces' edges (each interior edge counted once per face using it).

    The sample spacing of a mesh: the image footprint of a vertex seen from the camera is
    about this length times the focal length over its depth. JAX in, JAX out (no gradient
    is needed by its users, but it is differentiable); NumPy in, float64 NumPy out.
    """
    xp = jnp if isinstance(vertices, jax.Array) else np
    v = vertices if xp is jnp else np.asarray(vertices, np.float64)
    f = np.asarray(faces, dtype=np.int64)
    a, b, c = v[..., f[:, 0], :], v[..., f[:, 1], :], v[..., f[:, 2], :]
    edges = xp.stack([b - a, c - b, a - c], axis=-2)
    sq = xp.sum(edges * edges, axis=-1)
    # Safe square root: a degenerate face (zero edge) has a finite gradient.
    safe = xp.where(sq > 0, sq, 1.0)
    return xp.mean(xp.where(sq > 0, xp.sqrt(safe), 0.0), axis=(-2, -1))
