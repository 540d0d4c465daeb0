"""Pose candidates: single-frame flips and jumps of the initial object pose, judged by the
objective itself before a window is solved.

Stage 2 estimates each frame's object pose on its own, so a frame can come with the object
turned 180 degrees about one of its symmetry-like axes (a box seen from a side with a similar
outline) or jumped 20-40 degrees away from its neighbours. Gradient descent from such a start
stays in the wrong basin: the rotation moves at most ``steps x lr`` per window, and the image
terms of a flipped box are locally flat. So, before the solve, a frame whose rotation is far
from what its neighbours predict (:func:`temporal_outliers`: at video rates an object turns
smoothly, a few degrees per frame) is offered a few alternatives:

* its own pose (candidate 0, kept on ties),
* the 180-degree turns about the asset's three principal axes through its centre,
* the neighbours' prediction (:func:`neighbour_prediction`; a frame that jumped),

each with the translation that keeps the asset centre where the frame's own pose puts it (a
flip or a jump is an orientation error; the centre is what the masks and depth pin down). The
per-frame data loss of the objective (``stage3_frame_losses``: SoG, silhouette, depth, joints,
contact; the frames are independent in these) judges every candidate in one batched
evaluation, and a frame moves to the best alternative only when that lowers its loss by more
than ``margin`` (objective units). Frames that agree with their neighbours and frozen
frames (shared with the previous window) keep their pose: there the image terms cannot be
trusted to tell a symmetric object's flips apart (measured: letting every frame choose flipped
good frames of a bottle and of an occluded box). Static shapes: ``1 + 3 + 1`` candidates for
every frame, in the same compiled program as the solve.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..geometry import so3_exp, so3_log
from ..objective import ObjectiveArgs, WindowVariables, stage3_frame_losses

__all__ = [
    "NUM_POSE_CANDIDATES",
    "choose_pose_candidates",
    "neighbour_prediction",
    "principal_flips",
    "temporal_outliers",
]

#: Own pose, three principal-axis flips, the neighbours' prediction.
NUM_POSE_CANDIDATES = 5


def principal_flips(points_local: Float[Array, "N 3"]) -> tuple[Float[Array, "3 3 3"], Array]:
    """The 180-degree rotations about the principal axes of ``points_local`` and their centre.

    ``F_k = 2 a_k a_k^T - I`` for the unit eigenvectors ``a_k`` of the points' covariance.
    """
    pts = jax.lax.stop_gradient(jnp.asarray(points_local))
    centre = jnp.mean(pts, axis=0)
    offset = pts - centre
    _, axes = jnp.linalg.eigh(offset.T @ offset / pts.shape[0])
    eye = jnp.eye(3, dtype=pts.dtype)
    flips = 2.0 * jnp.einsum("ik,jk->kij", axes, axes) - eye[None]
    return flips, centre


def _angle(a: Array, b: Array) -> Array:
    """Geodesic angle between rotation stacks (radians)."""
    return jnp.linalg.norm(so3_log(jnp.einsum("tij,tkj->tik", a, b)), axis=-1)


def _geodesic(a: Array, b: Array, fraction) -> Array:
    """``exp(fraction log(b a^T)) a``: the rotation a fraction of the way from a to b."""
    step = so3_log(jnp.einsum("tij,tkj->tik", b, a))
    return jnp.einsum("tij,tjk->tik", so3_exp(fraction * step), a)


def neighbour_prediction(rotations: Float[Array, "T 3 3"], valid) -> tuple[Array, Array]:
    """Each frame's rotation as its neighbours predict it, and whether they can.

    Inside the window the geodesic midpoint of frames t-1 and t+1 (constant angular
    velocity); at the first (last) valid frame the next (previous) frame's rotation (an
    extrapolation from two frames would double the error of the nearer one). Returns
    ``(predicted [T,3,3], available [T])``; padding frames predict nothing and are no
    neighbours.
    """
    rot = jax.lax.stop_gradient(jnp.asarray(rotations))
    valid = jnp.asarray(valid, bool)
    n = rot.shape[0]

    def shifted(k):
        pos = jnp.arange(n) + k
        idx = jnp.clip(pos, 0, n - 1)
        return rot[idx], (pos >= 0) & (pos < n) & valid[idx]

    (prev, has_prev), (nxt, has_next) = shifted(-1), shifted(1)
    interior = has_prev & has_next
    pick = lambda m, x, y: jnp.where(m[:, None, None], x, y)
    predicted = pick(interior, _geodesic(prev, nxt, 0.5), pick(has_next, nxt, prev))
    return predicted, valid & (has_prev | has_next)


def temporal_outliers(rotations: Float[Array, "T 3 3"], valid, threshold) -> Array:
    """Frames more than ``threshold`` (radians) from what their neighbours predict.

    The prediction (:func:`neighbour_prediction`) assumes constant angular velocity over
    three frames, so fast but smooth motion is no outlier, while a lone flipped or jumped
    Stage 2 frame is. A jump of J also moves its neighbours' predictions by about J / 2 (J
    at a window edge), so they may be flagged too; the objective then keeps their own pose.
    """
    predicted, available = neighbour_prediction(rotations, valid)
    rot = jax.lax.stop_gradient(jnp.asarray(rotations))
    return available & (_angle(rot, predicted) > threshold)


def _candidate_rotations(own: Float[Array, "T 3 3"], flips, predicted) -> Array:
    """[C, T, 3, 3]: own, own x each flip (local frame), the neighbours' prediction."""
    flipped = jnp.einsum("tij,kjl->ktil", own, flips)
    return jnp.concatenate([own[None], flipped, predicted[None]], axis=0)


def choose_pose_candidates(
    y0: WindowVariables, args: ObjectiveArgs, margin, threshold
) -> tuple[WindowVariables, Array]:
    """``y0`` with each frame's object pose replaced by its best candidate, and the choice.

    The rotation variables are deltas around ``args.data.object_rotation_ref``; a chosen
    candidate R' enters as the delta ``log(R' R_ref^T)`` (a flip: an angle of pi, where
    ``so3_log`` is well conditioned and ``so3_exp`` smooth). Only frames that
    :func:`temporal_outliers` flags (``threshold`` radians) may move: on a frame that agrees
    with its neighbours the image terms cannot tell a symmetric object's flips apart reliably
    (a bottle about its axis, a box about its face normal under occlusion), and letting them
    choose there flips good frames. Returns also the index of the chosen candidate per frame
    (0: own pose kept).
    """
    data = args.data
    base = jax.lax.stop_gradient(jnp.asarray(data.object_rotation_ref))
    own = jnp.einsum("tij,tjk->tik", so3_exp(y0.object_rotation), base)
    flips, centre = principal_flips(args.object_sog.means)
    predicted = neighbour_prediction(own, data.valid)[0]
    rots = _candidate_rotations(own, flips, predicted)
    deltas = so3_log(jnp.einsum("ctij,tkj->ctik", rots, base))
    # Keep the asset centre in place: s R c + t = s R' c + t'.
    shift = y0.object_scale * jnp.einsum("ctij,j->cti", own[None] - rots, centre)
    trans = y0.object_translation[None] + shift

    def with_pose(delta, translation):
        return eqx.tree_at(
            lambda v: (v.object_rotation, v.object_translation), y0, (delta, translation)
        )

    losses = jax.lax.map(lambda c: stage3_frame_losses(with_pose(*c), args), (deltas, trans))
    losses = jnp.where(jnp.isnan(losses), jnp.inf, losses)
    own_loss = losses[0]
    best = jnp.argmin(losses, axis=0)
    gain = own_loss - jnp.min(losses, axis=0)
    outlier = temporal_outliers(own, data.valid, threshold)
    movable = outlier & ~jnp.asarray(data.frozen, bool)
    better = movable & jnp.isfinite(gain) & (gain > margin)
    choice = jnp.where(better, best, 0)
    frames = jnp.arange(own.shape[0])
    chosen = with_pose(deltas[choice, frames], trans[choice, frames])
    return chosen, choice
