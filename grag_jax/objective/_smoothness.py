"""Smoothness term: second differences of translations and of object orientation.

    L_smooth = sum_t |D2 tau^h_t|^2 + |D2 tau^o_t|^2 + lambda_R |D omega^o_t|^2
               + lambda_A |D2 theta_t|^2 + lambda_O |D omega^h_t|^2

``omega_t = log(R_{t+1} R_t^T)`` is the rotational velocity between consecutive frames (what
consecutive quaternions induce); its first difference is the angular acceleration, the
rotational counterpart of D2 tau (the paper's "object angular acceleration"). A difference is
counted only when all frames it involves are valid; frozen frames take part (with no gradient
of their own), which is what ties a window to the previous one. The second hand of a
two-hand window adds its own translation's ``|D2 tau^h'_t|^2`` over the frames where it is
present (`translation_smoothness`).

The last two are ours (`hand_pose_smoothness`): the hand's articulation ``theta_t`` (MANO
axis-angle, 45 values) and its global orientation's angular acceleration ``D omega^h_t``. The
paper smooths translations only; a per-frame hand regressor's articulation jitters from frame
to frame, and the image terms, which see a finger's outline and joints a few pixels at a
time, do not take that jitter out (docs/OBJECTIVE.md, "Smoothness").
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float

from ..geometry import so3_log

__all__ = [
    "smoothness_by_frame",
    "smoothness_loss",
    "hand_pose_smoothness",
    "hand_pose_smoothness_by_frame",
    "translation_smoothness",
    "translation_smoothness_by_frame",
]


def _second_difference(x: Array) -> Array:
    return x[2:] - 2.0 * x[1:-1] + x[:-2]


def _angular_acceleration(rotation: Array) -> Array:
    """[T-2, 3] first differences of the angular velocity ``log(R_{t+1} R_t^T)``."""
    rot = jnp.asarray(rotation)
    omega = so3_log(rot[1:] @ jnp.swapaxes(rot[:-1], -1, -2))
    return omega[1:] - omega[:-1]


def _all_valid(valid) -> Array:
    valid = jnp.asarray(valid, bool)
    return valid[2:] & valid[1:-1] & valid[:-2]


def _differences(hand_translation, object_translation, object_rotation, valid, lambda_r):
    """[T-2] terms of L_smooth, one per second difference (0 where a frame is invalid)."""
    th = _second_difference(jnp.asarray(hand_translation))
    to = _second_difference(jnp.asarray(object_translation))
    domega = _angular_acceleration(object_rotation)
    per = jnp.sum(th**2, -1) + jnp.sum(to**2, -1) + lambda_r * jnp.sum(domega**2, -1)
    return jnp.where(_all_valid(valid), per, 0.0)


def _hand_pose_differences(pose, rotation, valid, lambda_articulation, lambda_orientation):
    """[T-2] hand pose terms, one per second difference (0 where a frame is not valid)."""
    dtheta = _second_difference(jnp.asarray(pose))
    domega = _angular_acceleration(rotation)
    per = lambda_articulation * jnp.sum(dtheta**2, -1) + lambda_orientation * jnp.sum(domega**2, -1)
    return jnp.where(_all_valid(valid), per, 0.0)


def hand_pose_smoothness(
    pose: Float[ArrayLike, "T P"],
    rotation: Float[ArrayLike, "T 3 3"],
    valid: Bool[ArrayLike, " T"],
    lambda_articulation,
    lambda_orientation,
) -> Float[Array, ""]:
    """``sum_t lambda_A |D2 theta_t|^2 + lambda_O |D omega_t|^2`` of one hand: its articulation's
    second differences and its global rotation's angular acceleration (m^2/rad^2 weights, as
    lambda_R), over the differences whose frames are all ``valid`` (0 for fewer than 3)."""
    return _window_sum(
        valid,
        lambda: _hand_pose_differences(
            pose, rotation, valid, lambda_articulation, lambda_orientation
        ),
    )


def hand_pose_smoothness_by_frame(
    pose: Float[ArrayLike, "T P"],
    rotation: Float[ArrayLike, "T 3 3"],
    valid: Bool[ArrayLike, " T"],
    lambda_articulation,
    lambda_orientation,
) -> Float[Array, " T"]:
    """Per frame, the `hand_pose_smoothness` terms it takes part in."""
    return _frame_sums(
        valid,
        lambda: _hand_pose_differences(
            pose, rotation, valid, lambda_articulation, lambda_orientation
        ),
    )


def smoothness_loss(
    hand_translation: Float[ArrayLike, "T 3"],
    object_translation: Float[ArrayLike, "T 3"],
    object_rotation: Float[ArrayLike, "T 3 3"],
    valid: Bool[ArrayLike, " T"],
    lambda_r,
) -> Float[Array, ""]:
    """L_smooth of one window (0 for fewer than 3 frames)."""
    return _window_sum(
        valid,
        lambda: _differences(
            hand_translation, object_translation, object_rotation, valid, lambda_r
        ),
    )


def smoothness_by_frame(
    hand_translation: Float[ArrayLike, "T 3"],
    object_translation: Float[ArrayLike, "T 3"],
    object_rotation: Float[ArrayLike, "T 3 3"],
    valid: Bool[ArrayLike, " T"],
    lambda_r,
) -> Float[Array, " T"]:
    """Per frame, the sum of the L_smooth terms it takes part in (each second difference
    spans three frames, so the entries add up to three times `smoothness_loss`).

    What changing one frame's pose alone changes in L_smooth, up to the terms that do not
    involve it: the pose candidates weigh a frame's alternatives by it.
    """
    return _frame_sums(
        valid,
        lambda: _differences(
            hand_translation, object_translation, object_rotation, valid, lambda_r
        ),
    )


def _window_sum(valid, differences) -> Array:
    """The sum of ``differences()`` ([T-2] terms), or 0 for a window of fewer than 3 frames
    (the shapes are static, so this is a trace-time choice)."""
    if jnp.shape(valid)[0] < 3:
        return jnp.zeros((), jnp.result_type(float))
    return jnp.sum(differences())


def _frame_sums(valid, differences) -> Array:
    """[T] per-frame sums of ``differences()`` (`_spread_to_frames`), zeros under 3 frames."""
    n = jnp.shape(valid)[0]
    if n < 3:
        return jnp.zeros(n, jnp.result_type(float))
    return _spread_to_frames(differences())


def _spread_to_frames(per: Array) -> Array:
    """[T] sums of the [T-2] second-difference terms each frame takes part in."""
    pad = jnp.zeros(2, per.dtype)
    # Frame t takes part in the differences centred on t-1, t and t+1: per[t-2..t].
    padded = jnp.concatenate([pad, per, pad])
    return padded[2:] + padded[1:-1] + padded[:-2]


def _translation_differences(translation, valid) -> Array:
    """[T-2] squared second differences of one translation (0 where a frame is not valid)."""
    second = _second_difference(jnp.asarray(translation))
    return jnp.where(_all_valid(valid), jnp.sum(second**2, -1), 0.0)


def translation_smoothness(
    translation: Float[ArrayLike, "T 3"], valid: Bool[ArrayLike, " T"]
) -> Float[Array, ""]:
    """``sum_t |D2 tau_t|^2`` over the differences whose frames are all ``valid`` (the second
    hand of a two-hand window: valid frames where it is present)."""
    return _window_sum(valid, lambda: _translation_differences(translation, valid))


def translation_smoothness_by_frame(
    translation: Float[ArrayLike, "T 3"], valid: Bool[ArrayLike, " T"]
) -> Float[Array, " T"]:
    """Per frame, the `translation_smoothness` terms it takes part in."""
    return _frame_sums(valid, lambda: _translation_differences(translation, valid))
