"""Triangle meshes: area-weighted vertex normals, edge lengths and evenly spread surface
samples, on the host or inside a traced program."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float, Int

__all__ = ["mean_edge_length", "surface_samples", "vertex_fans", "vertex_normals"]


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


def surface_samples(
    faces: Int[ArrayLike, "F 3"], level: int
) -> tuple[Int[np.ndarray, "S 3"], Float[np.ndarray, "S 3"]]:
    """Host topology of points spread evenly over a triangle mesh, each stored once.

    The samples are the nodes of every face's barycentric grid with ``level`` steps per edge:
    each vertex, ``level - 1`` points along each edge (shared by its faces) and the grid's
    interior points of each face, so their spacing is about the mean edge length over
    ``level``. Returns ``(indices, weights)``, int32 and float64 ``[S, 3]``: sample ``s`` is
    ``sum_k weights[s, k] * vertices[indices[s, k]]`` (linear in the vertices, so it can be
    evaluated on posed vertices inside a traced program). ``level = 1`` gives the vertices
    of the faces. Why: a point z-buffer of the vertices alone must spread each vertex over
    about an edge to leave no holes, and so covers more than the surface does.
    """
    if int(level) != level or level < 1:
        raise ValueError(f"surface_samples: level must be a positive integer, got {level!r}")
    level = int(level)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    used = np.unique(f)
    indices = [np.repeat(used[:, None], 3, axis=1)]
    weights = [np.tile([1.0, 0.0, 0.0], (used.size, 1))]
    if level > 1 and f.size:
        edges = np.unique(np.sort(f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
        t = np.arange(1, level) / level
        indices.append(np.repeat(np.c_[edges, edges[:, :1]], t.size, axis=0))
        weights.append(np.tile(np.c_[1.0 - t, t, np.zeros_like(t)], (len(edges), 1)))
        inner = [(i, j, level - i - j) for i in range(1, level) for j in range(1, level - i)]
        if inner:
            bary = np.asarray(inner, np.float64) / level
            indices.append(np.repeat(f, len(bary), axis=0))
            weights.append(np.tile(bary, (len(f), 1)))
    return np.concatenate(indices).astype(np.int32), np.concatenate(weights)


def vertex_fans(faces: Int[ArrayLike, "F 3"], num_vertices: int) -> Int[np.ndarray, "V K 2"]:
    """Host topology of each vertex's fan: the edge opposite the vertex in every face using it.

    Row ``i`` lists, for each face ``(i, b, c)`` around vertex ``i`` (rotated so that ``i``
    comes first, which keeps the faces' winding), the pair ``(b, c)``; ``K`` is the largest
    number of faces at one vertex, and shorter rows are padded with ``(i, i)``, a degenerate
    triangle that covers nothing. int32. Why: whether a vertex lies on the outline of its
    mesh's projection is decided by the image of its fan alone (the fan leaves a gap around
    the vertex), and a static ``[V, K, 2]`` table gathers it inside a traced program.
    """
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    num_vertices = int(num_vertices)
    if f.size and (f.min() < 0 or f.max() >= num_vertices):
        raise ValueError(
            f"vertex_fans: faces index vertices 0..{num_vertices - 1}, got {f.min()}..{f.max()}"
        )
    # Each face three times, once with each corner first: (corner, next, after next).
    rotated = np.concatenate([f, f[:, [1, 2, 0]], f[:, [2, 0, 1]]])
    order = np.argsort(rotated[:, 0], kind="stable")
    rotated = rotated[order]
    counts = np.bincount(rotated[:, 0], minlength=num_vertices)
    width = max(int(counts.max()) if counts.size else 0, 1)
    fans = np.repeat(np.arange(num_vertices)[:, None, None], width, axis=1).repeat(2, axis=2)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(len(rotated)) - starts[rotated[:, 0]]
    fans[rotated[:, 0], slot] = rotated[:, 1:]
    return fans.astype(np.int32)
