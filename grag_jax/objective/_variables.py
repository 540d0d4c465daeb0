"""The variables y of one window and how they pose the object and the hand.

Rotations are optimised as 3-vector deltas in the tangent space around a fixed reference per
frame (the initial pose, stored in :class:`~grag_jax.objective.WindowData`):
``R = so3_exp(delta) @ R_ref``. The map is smooth with an invertible differential for
``|delta| < 2 pi``, so there is no singularity near the initial pose (delta = 0), whatever the
reference is; axis-angle of the absolute rotation would have one at 180 degrees, Euler angles
at gimbal lock. The hand's global orientation uses the same delta, applied about the posed
wrist (MANO rotates about its root joint), so the exported MANO parameters are
``global_orient = log(exp(delta) exp(orient_ref))`` with ``transl`` unchanged.

Frames marked ``frozen`` in the data (the frame a window shares with the previous one) keep
their values: their per-frame entries pass through ``stop_gradient``, so their gradient is
exactly zero and AdamW (weight decay 0) leaves them where the previous window put them, while
the smoothness term still ties the new frames to them. The three scales are shared by the
whole window (and, carried from window to window, by the sequence).

The third scale is the depth map's: monocular metric depth (Depth Anything and its kind) is
right up to a global factor of a few to twenty percent, and a depth term that trusts it
moves the hand and the object along their rays by that factor. The depth terms read the map
as ``depth_scale * D``; what fixes the factor is the hand's image size, the one metric
anchor in the inputs (its shape is known). At ``depth_scale = 1`` with its learning rate 0
the terms are the paper's, which takes the map as metric.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from ..geometry import so3_exp, so3_log, transform_points
from ..hand import hand_forward

__all__ = [
    "HandVariables",
    "WindowVariables",
    "freeze_frames",
    "hand_rotations",
    "hand_world",
    "object_pose",
    "object_points_world",
    "window_parameters",
]


class HandVariables(eqx.Module):
    """One hand's variables in a window: the second hand of a two-hand window (the tracked
    hand keeps `WindowVariables`' flat ``hand_*`` fields; `WindowVariables.main_hand` gives
    them in this form)."""

    pose: Float[Array, "T 45"]  # MANO articulation, axis-angle, flat-hand convention
    orient: Float[Array, "T 3"]  # tangent delta around HandData.orient_ref
    translation: Float[Array, "T 3"]
    scale: Float[Array, ""]

    @classmethod
    def initial(cls, pose, translation, scale, dtype=None) -> HandVariables:
        """Variables at the reference orientation (zero orientation deltas)."""
        dtype = dtype or jnp.result_type(float)
        translation = jnp.asarray(translation, dtype)
        t = translation.shape[0]
        pose = jnp.asarray(pose, dtype)
        if pose.shape != (t, 45) or translation.shape != (t, 3):
            raise ValueError(
                f"HandVariables.initial: pose must be ({t}, 45) and translation ({t}, 3), "
                f"got {pose.shape} and {translation.shape}"
            )
        return cls(
            pose=pose,
            orient=jnp.zeros((t, 3), dtype),
            translation=translation,
            scale=jnp.asarray(scale, dtype),
        )


class WindowVariables(eqx.Module):
    """Optimisation variables of one window (leading axis T = frames; scales are scalars)."""

    object_rotation: Float[Array, "T 3"]  # tangent delta around WindowData.object_rotation_ref
    object_translation: Float[Array, "T 3"]
    object_scale: Float[Array, ""]
    hand_pose: Float[Array, "T 45"]  # MANO articulation, axis-angle, flat-hand convention
    hand_orient: Float[Array, "T 3"]  # tangent delta around WindowData.hand_orient_ref
    hand_translation: Float[Array, "T 3"]
    hand_scale: Float[Array, ""]
    depth_scale: Float[Array, ""]  # the factor the depth map is read with (1: metric)
    # The second hand of a two-hand window (None: a single-hand window, today's program).
    other_hand: HandVariables | None = None

    @property
    def main_hand(self) -> HandVariables:
        """The tracked hand's variables as a `HandVariables`."""
        return HandVariables(
            self.hand_pose, self.hand_orient, self.hand_translation, self.hand_scale
        )

    @classmethod
    def initial(
        cls,
        object_translation: Float[ArrayLike, "T 3"],
        object_scale,
        hand_pose: Float[ArrayLike, "T 45"],
        hand_translation: Float[ArrayLike, "T 3"],
        hand_scale,
        dtype=None,
        depth_scale=1.0,
    ) -> WindowVariables:
        """Variables at the reference pose (zero rotation deltas)."""
        dtype = dtype or jnp.result_type(float)
        ot = jnp.asarray(object_translation, dtype)
        t = ot.shape[0]
        for name, arr, shape in (
            ("object_translation", ot, (t, 3)),
            ("hand_pose", np.asarray(hand_pose), (t, 45)),
            ("hand_translation", np.asarray(hand_translation), (t, 3)),
        ):
            if arr.shape != shape:
                raise ValueError(
                    f"WindowVariables.initial: {name} must be {shape}, got {arr.shape}"
                )
        return cls(
            object_rotation=jnp.zeros((t, 3), dtype),
            object_translation=ot,
            object_scale=jnp.asarray(object_scale, dtype),
            hand_pose=jnp.asarray(hand_pose, dtype),
            hand_orient=jnp.zeros((t, 3), dtype),
            hand_translation=jnp.asarray(hand_translation, dtype),
            hand_scale=jnp.asarray(hand_scale, dtype),
            depth_scale=jnp.asarray(depth_scale, dtype),
        )


def freeze_frames(y: WindowVariables, frozen: Bool[ArrayLike, " T"]) -> WindowVariables:
    """``stop_gradient`` on the per-frame entries of frozen frames (values unchanged)."""
    frozen = jnp.asarray(frozen, bool)

    def per_frame(a):
        mask = frozen.reshape((-1,) + (1,) * (a.ndim - 1))
        return jnp.where(mask, jax.lax.stop_gradient(a), a)

    y = eqx.tree_at(
        lambda v: (
            v.object_rotation,
            v.object_translation,
            v.hand_pose,
            v.hand_orient,
            v.hand_translation,
        ),
        y,
        replace_fn=per_frame,
    )
    if y.other_hand is not None:
        y = eqx.tree_at(
            lambda v: (v.other_hand.pose, v.other_hand.orient, v.other_hand.translation),
            y,
            replace_fn=per_frame,
        )
    return y


def object_pose(y: WindowVariables, rotation_ref: Float[ArrayLike, "T 3 3"]):
    """Per-frame object rotation ``exp(delta) R_ref`` [T,3,3], translation [T,3], scale."""
    rot = so3_exp(y.object_rotation) @ jnp.asarray(rotation_ref)
    return rot, y.object_translation, y.object_scale


def object_points_world(rotation, translation, scale, points_local: Float[ArrayLike, "N 3"]):
    """``X_w = s R x + t`` for every frame: [T,N,3]."""
    return transform_points(rotation, translation, scale * jnp.asarray(points_local)[None])


def hand_world(
    y: WindowVariables | HandVariables, orient_ref: Float[ArrayLike, "T 3"], hand, betas
):
    """Posed hand vertices [T,V,3] and joints [T,21,3] in the world frame.

    ``y`` is a window's variables (its tracked hand) or one hand's `HandVariables` (the other
    hand of a two-hand window, with its own model, e.g. the left one, and betas): both hands
    are posed by this one function.
    """
    h = y.main_hand if isinstance(y, WindowVariables) else y

    def one(pose, ref, transl, delta):
        out = hand_forward(hand, betas, pose, ref, transl, h.scale)
        wrist = out.joints[0]
        rot = so3_exp(delta)
        verts = (out.vertices - wrist) @ rot.T + wrist
        joints = (out.joints - wrist) @ rot.T + wrist
        return verts, joints

    return jax.vmap(one)(h.pose, jnp.asarray(orient_ref), h.translation, h.orient)


def window_parameters(y: WindowVariables, rotation_ref, orient_ref) -> dict[str, np.ndarray]:
    """Absolute per-frame parameters in the sequence-format conventions (host NumPy).

    ``object_R`` [T,3,3], ``object_t`` [T,3], ``object_scale``, ``hand_pose`` [T,45],
    ``hand_global_orient`` [T,3] (axis-angle), ``hand_transl`` [T,3], ``hand_scale``,
    ``depth_scale``.
    """
    rot, orient = _absolute_rotations(y, rotation_ref, orient_ref)
    return {
        "object_R": np.asarray(rot),
        "object_t": np.asarray(y.object_translation),
        "object_scale": float(y.object_scale),
        "hand_pose": np.asarray(y.hand_pose),
        "hand_global_orient": np.asarray(orient),
        "hand_transl": np.asarray(y.hand_translation),
        "hand_scale": float(y.hand_scale),
        "depth_scale": float(y.depth_scale),
    }


@eqx.filter_jit
def _absolute_rotations(y: WindowVariables, rotation_ref, orient_ref):
    """Object rotations [T,3,3] and hand orientations [T,3] (one program, not one per op)."""
    rot, _, _ = object_pose(y, rotation_ref)
    return rot, so3_log(hand_rotations(y.main_hand, orient_ref))


def hand_rotations(h: HandVariables, orient_ref: Float[ArrayLike, "T 3"]) -> Float[Array, "T 3 3"]:
    """One hand's global rotations: its tangent delta applied to its reference orientation
    (``exp(delta) exp(orient_ref)``, the rotation `hand_world` poses the hand with)."""
    return so3_exp(h.orient) @ so3_exp(jnp.asarray(orient_ref))
