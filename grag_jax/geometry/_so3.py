"""Rotations in 3D: exponential and logarithm maps, quaternions, 6D representation.

Every function is batched over leading axes, works in float32 and float64, and is NaN-safe
at its singular points (zero angle, angle pi) in both value and gradient. Singular branches
use the ``jnp.where`` double-where pattern (as jaxlie's SO3 does): the unsafe branch is fed a
safe dummy input so its gradient stays finite where it is masked out.

Quaternions are (w, x, y, z), Hamilton convention, and represent the same rotation as the
matrix ``quat_to_matrix(q)`` acting on column vectors.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

_SMALL_ANGLE = 1e-4


def _eps(x: Array) -> float:
    return float(jnp.finfo(x.dtype).eps)


def skew(v: Float[ArrayLike, "*batch 3"]) -> Float[Array, "*batch 3 3"]:
    """Cross-product matrix: ``skew(a) @ b == cross(a, b)``."""
    v = jnp.asarray(v)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    zero = jnp.zeros_like(x)
    return jnp.stack(
        [
            jnp.stack([zero, -z, y], axis=-1),
            jnp.stack([z, zero, -x], axis=-1),
            jnp.stack([-y, x, zero], axis=-1),
        ],
        axis=-2,
    )


def so3_exp(omega: Float[ArrayLike, "*batch 3"]) -> Float[Array, "*batch 3 3"]:
    """Rodrigues' formula: axis-angle vector (angle = norm, radians) to rotation matrix.

    Near zero angle the Taylor series of sin(t)/t and (1-cos t)/t^2 replaces the closed form,
    so the value and every derivative are finite at omega = 0.
    """
    omega = jnp.asarray(omega)
    if not jnp.issubdtype(omega.dtype, jnp.floating):
        omega = omega.astype(jnp.float32)
    theta_sq = jnp.sum(omega**2, axis=-1)
    small = theta_sq < _SMALL_ANGLE**2
    safe_theta_sq = jnp.where(small, 1.0, theta_sq)
    safe_theta = jnp.sqrt(safe_theta_sq)
    a = jnp.where(
        small, 1.0 - theta_sq / 6.0 + theta_sq**2 / 120.0, jnp.sin(safe_theta) / safe_theta
    )
    b = jnp.where(
        small,
        0.5 - theta_sq / 24.0 + theta_sq**2 / 720.0,
        (1.0 - jnp.cos(safe_theta)) / safe_theta_sq,
    )
    k = skew(omega)
    eye = jnp.eye(3, dtype=omega.dtype)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def so3_log(rotation: Float[ArrayLike, "*batch 3 3"]) -> Float[Array, "*batch 3"]:
    """Rotation matrix to axis-angle vector with angle in [0, pi].

    Goes through the quaternion, whose logarithm ``2 atan2(|v|, w) v/|v|`` is well conditioned
    at every angle including pi (unlike ``arccos((tr R - 1)/2)``).
    """
    return quat_to_axis_angle(matrix_to_quat(rotation))


def axis_angle_to_quat(omega: Float[ArrayLike, "*batch 3"]) -> Float[Array, "*batch 4"]:
    """Axis-angle vector to unit quaternion (w, x, y, z)."""
    omega = jnp.asarray(omega)
    theta_sq = jnp.sum(omega**2, axis=-1)
    small = theta_sq < _SMALL_ANGLE**2
    safe_theta = jnp.sqrt(jnp.where(small, 1.0, theta_sq))
    half = 0.5 * safe_theta
    # sin(theta/2)/theta, by its series near zero.
    scale = jnp.where(small, 0.5 - theta_sq / 48.0, jnp.sin(half) / safe_theta)
    w = jnp.where(small, 1.0 - theta_sq / 8.0, jnp.cos(half))
    return jnp.concatenate([w[..., None], scale[..., None] * omega], axis=-1)


def quat_to_axis_angle(quat: Float[ArrayLike, "*batch 4"]) -> Float[Array, "*batch 3"]:
    """Unit quaternion (w, x, y, z) to axis-angle vector with angle in [0, pi].

    q and -q give the same result (the sign is chosen so that w >= 0).
    """
    quat = jnp.asarray(quat)
    quat = jnp.where(quat[..., :1] < 0.0, -quat, quat)
    w = quat[..., 0]
    v = quat[..., 1:]
    norm_sq = jnp.sum(v**2, axis=-1)
    small = norm_sq < _SMALL_ANGLE**2
    safe_norm = jnp.sqrt(jnp.where(small, 1.0, norm_sq))
    safe_w = jnp.where(small, 1.0, w)
    # 2 atan2(n, w) / n; near n = 0 its series in n with w ~ 1.
    factor = jnp.where(
        small,
        2.0 / safe_w - (2.0 / 3.0) * norm_sq / safe_w**3,
        2.0 * jnp.arctan2(safe_norm, w) / safe_norm,
    )
    return factor[..., None] * v


def quat_to_matrix(quat: Float[ArrayLike, "*batch 4"]) -> Float[Array, "*batch 3 3"]:
    """Quaternion (w, x, y, z) to rotation matrix; the input is normalised first."""
    quat = jnp.asarray(quat)
    norm_sq = jnp.sum(quat**2, axis=-1, keepdims=True)
    quat = quat / jnp.sqrt(jnp.where(norm_sq > 0.0, norm_sq, 1.0))
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def matrix_to_quat(rotation: Float[ArrayLike, "*batch 3 3"]) -> Float[Array, "*batch 4"]:
    """Rotation matrix to unit quaternion (w, x, y, z) with w >= 0.

    Uses the four-case method (Shepperd): each case divides by the largest of the four
    quantities 1 +- r00 +- r11 +- r22, so no case is evaluated near its singularity; the
    unused cases are fed a safe denominator.
    """
    r = jnp.asarray(rotation)
    r00, r01, r02 = r[..., 0, 0], r[..., 0, 1], r[..., 0, 2]
    r10, r11, r12 = r[..., 1, 0], r[..., 1, 1], r[..., 1, 2]
    r20, r21, r22 = r[..., 2, 0], r[..., 2, 1], r[..., 2, 2]
    candidates = jnp.stack(
        [
            1.0 + r00 + r11 + r22,
            1.0 + r00 - r11 - r22,
            1.0 - r00 + r11 - r22,
            1.0 - r00 - r11 + r22,
        ],
        axis=-1,
    )
    best = jnp.argmax(candidates, axis=-1)
    # Each case: q * 4 s, with s = sqrt(candidate)/2; unnormalised then normalised.
    q_w = jnp.stack([candidates[..., 0], r21 - r12, r02 - r20, r10 - r01], -1)
    q_x = jnp.stack([r21 - r12, candidates[..., 1], r01 + r10, r02 + r20], -1)
    q_y = jnp.stack([r02 - r20, r01 + r10, candidates[..., 2], r12 + r21], -1)
    q_z = jnp.stack([r10 - r01, r02 + r20, r12 + r21, candidates[..., 3]], -1)
    stacked = jnp.stack([q_w, q_x, q_y, q_z], axis=-2)
    quat = jnp.take_along_axis(stacked, best[..., None, None], axis=-2)[..., 0, :]
    pivot = jnp.take_along_axis(candidates, best[..., None], axis=-1)
    quat = quat * (0.5 / jnp.sqrt(jnp.maximum(pivot, _eps(quat))))
    return jnp.where(quat[..., :1] < 0.0, -quat, quat)


def quat_multiply(
    q1: Float[ArrayLike, "*batch 4"], q2: Float[ArrayLike, "*batch 4"]
) -> Float[Array, "*batch 4"]:
    """Hamilton product ``q1 * q2`` (apply q2 first, then q1)."""
    q1 = jnp.asarray(q1)
    q2 = jnp.asarray(q2)
    w1, x1, y1, z1 = q1[..., 0], q1[..., 1], q1[..., 2], q1[..., 3]
    w2, x2, y2, z2 = q2[..., 0], q2[..., 1], q2[..., 2], q2[..., 3]
    return jnp.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def quat_conjugate(quat: Float[ArrayLike, "*batch 4"]) -> Float[Array, "*batch 4"]:
    """Conjugate (the inverse of a unit quaternion)."""
    quat = jnp.asarray(quat)
    return quat * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=quat.dtype)


def rotation_6d_to_matrix(r6: Float[ArrayLike, "*batch 6"]) -> Float[Array, "*batch 3 3"]:
    """Zhou et al. (2019) continuous 6D representation (first two columns) to a rotation.

    Gram-Schmidt on the two 3-vectors; the columns of the result are (b1, b2, b1 x b2).
    """
    r6 = jnp.asarray(r6)
    a1, a2 = r6[..., :3], r6[..., 3:]
    b1 = _normalize(a1)
    b2 = _normalize(a2 - jnp.sum(b1 * a2, axis=-1, keepdims=True) * b1)
    b3 = jnp.cross(b1, b2)
    return jnp.stack([b1, b2, b3], axis=-1)


def matrix_to_rotation_6d(rotation: Float[ArrayLike, "*batch 3 3"]) -> Float[Array, "*batch 6"]:
    """The first two columns of a rotation matrix, concatenated."""
    rotation = jnp.asarray(rotation)
    return jnp.concatenate([rotation[..., :, 0], rotation[..., :, 1]], axis=-1)


def rotation_angle_between(
    r1: Float[ArrayLike, "*batch 3 3"], r2: Float[ArrayLike, "*batch 3 3"]
) -> Float[Array, "*batch"]:
    """Geodesic angle (radians) between two rotations, ``|log(R1^T R2)|``."""
    r1 = jnp.asarray(r1)
    r2 = jnp.asarray(r2)
    rel = jnp.swapaxes(r1, -1, -2) @ r2
    omega = so3_log(rel)
    norm_sq = jnp.sum(omega**2, axis=-1)
    positive = norm_sq > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, norm_sq, 1.0)), 0.0)


def _normalize(v: Array) -> Array:
    norm_sq = jnp.sum(v**2, axis=-1, keepdims=True)
    safe = jnp.where(norm_sq > _eps(v), norm_sq, 1.0)
    return v / jnp.sqrt(safe)
