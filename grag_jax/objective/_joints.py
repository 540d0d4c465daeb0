"""2D joint term: confidence-weighted reprojection of the 21 hand joints (supp. eq. 12).

    L_j2d = sum_t sum_l conf_{t,l} |Pi_t(J_{t,l}) - u_{t,l}|^2      (pixels^2)

The paper writes the unweighted sum; weighting by the detector's confidence (0 for a joint
that was not detected) is the usual reading and lets missing detections drop out. Joints
behind the camera are skipped.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..geometry import project_points

__all__ = ["joints2d_frame_loss"]


def joints2d_frame_loss(
    joints_world: Float[ArrayLike, "21 3"],
    intrinsics: Float[ArrayLike, "3 3"],
    rotation_wc: Float[ArrayLike, "3 3"],
    translation_wc: Float[ArrayLike, " 3"],
    joints2d: Float[ArrayLike, "21 2"],
    conf: Float[ArrayLike, " 21"],
) -> Float[Array, ""]:
    uv, _, in_front = project_points(intrinsics, rotation_wc, translation_wc, joints_world)
    err = jnp.sum((uv - jnp.asarray(joints2d)) ** 2, axis=-1)
    return jnp.sum(jnp.where(in_front, jnp.asarray(conf) * err, 0.0))
