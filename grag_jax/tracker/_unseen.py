"""A hand the images do not show keeps its input, moved by the correction of the frames that do.

In a frame without any image evidence of a hand (no pixel of its mask, no confident 2D joint
inside the image: it has left the picture, or something hides it entirely) every data term
of that hand is zero, and what moves its variables there is the smoothness term alone, which
penalises acceleration, not velocity: the solve carries the hand on along the last seen
frames' motion, away from where Stage 2 put it (a hand that leaves the image at a
sequence's end went on towards the camera at the last frames' speed, tens of millimetres
from its input). Nothing in the images says that is better than the input. So after the
solve the hand's translation and orientation in such a frame are its starting values moved
by the correction the solve made in the seen frames around it: the nearest one's where
there is one on one side only (a sequence's or a window's end), interpolated linearly in
time between the two where it lies between seen frames (an occlusion). The articulation
keeps its starting value: a finger's correction in one frame says little about another
frame (the sequential warm start does not carry it either). Frames the window shares with
its predecessor (``WindowData.frozen``) keep what that window gave them; a window that sees
the hand in none of its frames keeps its starting values.

The starting values are those the window's solve started from: in sequential mode the
initialisation moved by the previous window's correction (the warm start), otherwise the
initialisation itself.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ..objective import HandVariables, WindowData, WindowVariables, in_image

__all__ = ["hand_seen", "hold_unseen_hands", "seen_neighbours"]


def hand_seen(
    mask_pixels: Float[ArrayLike, " T"],
    joints2d: Float[ArrayLike, "T 21 2"],
    joints2d_conf: Float[ArrayLike, "T 21"],
    height: int,
    width: int,
) -> Bool[Array, " T"]:
    """Frames in which the images show the hand: a mask pixel, or a 2D joint with confidence
    above 0 inside the image (`grag_jax.objective.in_image`, the data terms' rule). A joint
    outside the image was not seen in it, whatever a detector reports for it."""
    inside = in_image(joints2d, height, width)
    joint_seen = jnp.any((jnp.asarray(joints2d_conf) > 0) & inside, axis=-1)
    return (jnp.asarray(mask_pixels) > 0) | joint_seen


def seen_neighbours(
    seen: Bool[ArrayLike, " T"],
) -> tuple[Int[Array, " T"], Int[Array, " T"], Float[Array, " T"]]:
    """For every frame, the seen frames before and after it (itself when seen) and the weight
    of the later one in a linear interpolation in time.

    Returns ``(before, after, w)``: a frame with seen frames on one side only takes that side's
    nearest (``before == after``, ``w`` 0); with none at all it is its own (``w`` 0). Integer
    arithmetic on indices; no division by zero (the span is at least 1 where it is used).
    """
    seen = jnp.asarray(seen, bool)
    t = seen.shape[0]
    idx = jnp.arange(t)
    # The last seen frame at or before each frame (-1: none), and the first at or after (t).
    before = jax.lax.cummax(jnp.where(seen, idx, -1), axis=0)
    after = jax.lax.cummin(jnp.where(seen, idx, t), axis=0, reverse=True)
    has_before, has_after = before >= 0, after < t
    before_ = jnp.where(has_before, before, jnp.where(has_after, after, idx))
    after_ = jnp.where(has_after, after, before_)
    span = jnp.maximum(after_ - before_, 1)
    w = jnp.where(has_before & has_after, (idx - before_) / span, 0.0)
    return before_, after_, w


def _hold_one(solved: HandVariables, start: HandVariables, seen, movable) -> HandVariables:
    """One hand's variables with its unseen, movable frames held (see the module)."""
    before, after, w = seen_neighbours(seen)
    # No seen frame in the window: no correction to carry, the starting values stay.
    any_seen = jnp.any(seen)
    hold = movable & ~seen

    def carry(a_start, a_solved):
        shape = (-1,) + (1,) * (a_start.ndim - 1)
        correction = a_solved - a_start
        wt = w.reshape(shape).astype(a_start.dtype)
        carried = (1.0 - wt) * correction[before] + wt * correction[after]
        carried = jnp.where(any_seen, carried, 0.0)
        return jnp.where(hold.reshape(shape), a_start + carried, a_solved)

    return HandVariables(
        pose=jnp.where(hold[:, None], start.pose, solved.pose),
        orient=carry(start.orient, solved.orient),
        translation=carry(start.translation, solved.translation),
        scale=solved.scale,
    )


def hold_unseen_hands(
    solved: WindowVariables, start: WindowVariables, data: WindowData
) -> WindowVariables:
    """``solved`` with every hand's frames that the images do not show held at ``start``
    moved by the seen frames' correction (module docstring). Valid frames only count as
    seen; frozen and padding frames are left as solved."""
    height, width = data.object_sdt.shape[-2:]
    valid = jnp.asarray(data.valid, bool)
    movable = valid & ~jnp.asarray(data.frozen, bool)
    seen = valid & hand_seen(
        data.mask_pixels[:, 1], data.joints2d, data.joints2d_conf, height, width
    )
    main = _hold_one(solved.main_hand, start.main_hand, seen, movable)
    out = eqx.tree_at(
        lambda y: (y.hand_pose, y.hand_orient, y.hand_translation),
        solved,
        (main.pose, main.orient, main.translation),
    )
    if solved.other_hand is not None and data.other_hand is not None:
        other = data.other_hand
        present = valid & jnp.asarray(other.present, bool)
        other_seen = present & hand_seen(
            other.mask_pixels, other.joints2d, other.joints2d_conf, height, width
        )
        held = _hold_one(solved.other_hand, start.other_hand, other_seen, movable & present)
        out = eqx.tree_at(lambda y: y.other_hand, out, held)
    return out
