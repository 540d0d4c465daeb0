"""Silhouette vertices: the contour generator of the hand mesh seen from a camera.

A vertex is on the contour generator when some faces around it turn toward the camera and
some turn away. This is the set of mesh points whose projection can lie on the image
silhouette; occlusion by other parts of the hand is not tested (the silhouette loss measures
the distance of these projections to the mask boundary, where occluded contour points cost
little because they project inside the mask anyway).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._model import HandModel


def _silhouette_single(vertices: Array, faces: np.ndarray, r_wc: Array, t_wc: Array) -> Array:
    vertices = jax.lax.stop_gradient(vertices)
    centre = -jnp.swapaxes(r_wc, -1, -2) @ t_wc  # camera centre in the world frame
    tri = vertices[faces]
    normal = jnp.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    to_camera = centre - tri.mean(axis=1)
    front = (jnp.sum(normal * to_camera, axis=-1) > 0).astype(vertices.dtype)
    num_v = vertices.shape[0]
    flat = faces.reshape(-1)
    front_count = jax.ops.segment_sum(jnp.repeat(front, 3), flat, num_segments=num_v)
    total = np.bincount(flat, minlength=num_v).astype(np.float64)
    back_count = jnp.asarray(total, dtype=vertices.dtype) - front_count
    return ((front_count > 0) & (back_count > 0)).astype(vertices.dtype)


def silhouette_weights(
    vertices: Float[ArrayLike, "*batch V 3"],
    model: HandModel,
    R_wc: Float[ArrayLike, "*batch 3 3"],
    t_wc: Float[ArrayLike, "*batch 3"],
) -> Float[Array, "*batch V"]:
    """1.0 for vertices on the contour generator seen from the camera, else 0.0 (no gradient).

    ``R_wc, t_wc`` are world-to-camera extrinsics; leading batch axes (frames) are vmapped.
    """
    vertices = jnp.asarray(vertices)
    r_wc = jnp.asarray(R_wc, dtype=vertices.dtype)
    t_wc = jnp.asarray(t_wc, dtype=vertices.dtype)
    faces = model.faces
    fn = lambda v, r, t: _silhouette_single(v, faces, r, t)
    for _ in range(vertices.ndim - 2):
        fn = jax.vmap(fn)
    return fn(vertices, r_wc, t_wc)
