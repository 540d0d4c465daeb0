"""Pose candidates: single-frame flips and jumps of the initial object pose, judged by the
objective itself before a window is solved.

Stage 2 estimates each frame's object pose on its own, so a frame can come with the object
turned 180 degrees about one of its symmetry-like axes (a box seen from a side with a similar
outline) or jumped 20-40 degrees away from its neighbours. Gradient descent from such a start
stays in the wrong basin: the rotation moves at most ``steps x lr`` per window, and the image
terms of a flipped box are locally flat. So, before the solve, a frame whose rotation is far
from both neighbours while they agree (:func:`temporal_outliers`: at video rates an object
turns smoothly, a few degrees per frame) is offered a few alternatives:

* its own pose (candidate 0, kept on ties),
* the 180-degree turns about the asset's three principal axes through its centre,
* the rotation of the nearest earlier and later frame that is not itself an outlier (a
  frame that jumped),

each with the translation that keeps the asset centre where the frame's own pose puts it (a
flip or a jump is an orientation error; the centre is what the masks and depth pin down). The
objective judges every candidate in one batched evaluation: the frame's data terms
(``stage3_frame_losses``: SoG, silhouette, depth, joints, contact; the frames are independent
in these) plus the smoothness terms it takes part in (``stage3_frame_smoothness``, its
neighbours at their own poses), which is the part of the objective that changing the frame
alone changes. A frame moves to the best alternative only when that lowers its score by more
than ``margin`` (objective units), and only to a candidate within ``2 threshold`` of a
neighbour. Without the smoothness part a flip that the image terms cannot tell apart (a
bottle seen end-on, with the hand still off at the initialisation) could stay: the
smoothness terms charge it for its half turn away from both neighbours as the solve would.
Frames that agree with their neighbours and frozen frames (shared with the previous window)
keep their pose: the image terms alone cannot be trusted to tell a symmetric
object's flips apart (measured: letting every frame choose flipped good frames of a bottle
and of an occluded box, and letting a frame next to an outlier choose flipped it too). Static
shapes: ``1 + 3 + 2`` candidates for every frame, in the same compiled program as the solve.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..geometry import so3_exp, so3_log
from ..objective import (
    ObjectiveArgs,
    WindowVariables,
    stage3_frame_losses,
    stage3_frame_smoothness,
)

__all__ = [
    "NUM_POSE_CANDIDATES",
    "agreeing_estimate",
    "consensus_frame",
    "choose_pose_candidates",
    "principal_flips",
    "temporal_outliers",
]

#: Own pose, three principal-axis flips, the previous and the next frame's rotation.
NUM_POSE_CANDIDATES = 6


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


def _shifted(rot: Array, valid: Array, k: int) -> tuple[Array, Array]:
    """Frame t + k of every frame t, and whether it exists and is valid."""
    n = rot.shape[0]
    pos = jnp.arange(n) + k
    idx = jnp.clip(pos, 0, n - 1)
    return rot[idx], (pos >= 0) & (pos < n) & valid[idx]


def temporal_outliers(rotations: Float[Array, "T 3 3"], valid, threshold) -> Array:
    """Frames whose rotation is far from both neighbours while the neighbours agree.

    Inside the window, frame t is an outlier when t-1 and t+1 are within ``2 threshold`` of
    each other (two frames of smooth motion) and t is farther than ``threshold`` plus half
    their difference from each (so fast but smooth motion is no outlier); at the first (last)
    valid frame when the next (previous) two frames are within ``2 threshold`` of each other
    and t is farther than ``threshold`` plus that step from the nearer one (one step at the
    edge may be as large as two inside: Stage 2's jitter alone reached 19 degrees between
    two frames of a handheld bottle, and the flip next to them stayed). A lone flipped or
    jumped Stage 2 frame is an outlier; a frame next to one is not, since its neighbours
    disagree. Two consecutive frames t, t+1 are outliers together when t-1 and t+2 are
    within ``3 threshold`` of each other and both frames are farther than ``threshold`` plus
    half that difference from each of them (Stage 2 repeating a flip for a frame); at the
    window's first (last) two frames when both are farther than ``2 threshold`` from frame 2
    (n-3) and that frame agrees with more of the window than the edge frame does (the rest
    of the window outvotes the pair; twice the threshold, since one large jitter step at an
    edge is no outlier).
    """
    rot = jax.lax.stop_gradient(jnp.asarray(rotations))
    valid = jnp.asarray(valid, bool)
    (prev, has_prev), (nxt, has_next) = _shifted(rot, valid, -1), _shifted(rot, valid, 1)
    (prev2, has_prev2), (next2, has_next2) = _shifted(rot, valid, -2), _shifted(rot, valid, 2)
    to_prev, to_next = _angle(rot, prev), _angle(rot, nxt)
    span = _angle(prev, nxt)
    interior = (
        has_prev
        & has_next
        & (span < 2.0 * threshold)
        & (jnp.minimum(to_prev, to_next) > threshold + 0.5 * span)
    )
    step_next, step_prev = _angle(nxt, next2), _angle(prev, prev2)
    first = (
        ~has_prev
        & has_next
        & has_next2
        & (step_next < 2.0 * threshold)
        & (to_next > threshold + step_next)
    )
    last = (
        has_prev
        & ~has_next
        & has_prev2
        & (step_prev < 2.0 * threshold)
        & (to_prev > threshold + step_prev)
    )
    # Pairs: frame t with t+1, judged by t-1 and t+2 (three steps of motion apart).
    span3 = _angle(prev, next2)
    far = threshold + 0.5 * span3
    pair_first = (
        has_prev
        & has_next
        & has_next2
        & (span3 < 3.0 * threshold)
        & (jnp.minimum(to_prev, _angle(rot, next2)) > far)
        & (jnp.minimum(_angle(nxt, prev), _angle(nxt, next2)) > far)
    )
    # Pairs at the window's edges (frames 0 and 1; the same at the end): in parallel mode a
    # window starts from Stage 2's poses, so a repeated flip on its first two frames has no
    # earlier frame to be judged by. The rest of the window judges them: they are outliers
    # when both are far from frame 2 and frame 2 agrees with more of the window's frames
    # than frame 0 does (agreement allows for the window's own motion, below).
    support = _support(rot, valid, threshold)
    edge_first = _edge_pair(rot, valid, threshold, support, 1)
    edge_last = _edge_pair(rot, valid, threshold, support, -1)
    after = lambda flags: jnp.concatenate([jnp.zeros(1, bool), flags[:-1]])
    before = lambda flags: jnp.concatenate([flags[1:], jnp.zeros(1, bool)])
    pair = pair_first | after(pair_first) | edge_first | after(edge_first)
    pair = pair | edge_last | before(edge_last)
    return valid & (interior | first | last | pair)


def _edge_pair(rot: Array, valid: Array, threshold, support: Array, k: int) -> Array:
    """The frame that opens (``k`` 1) or closes (-1) the window, when it and the frame after
    (before) it are a pair that the rest of the window outvotes (see `temporal_outliers`)."""
    (near, has_near), (judge, has_judge) = _shifted(rot, valid, k), _shifted(rot, valid, 2 * k)
    return (
        ~_shifted(rot, valid, -k)[1]
        & has_near
        & has_judge
        & _shifted(rot, valid, 3 * k)[1]
        & (_angle(rot, judge) > 2.0 * threshold)
        & (_angle(near, judge) > 2.0 * threshold)
        & (jnp.roll(support, -2 * k) > support)
    )


def _support(rot: Array, valid: Array, threshold) -> Array:
    """How many valid frames of the window agree with each frame: within ``2 threshold``
    plus the window's typical per-frame turn (the median step between consecutive valid
    frames, which a flip or two does not move) times their distance in frames."""
    n = rot.shape[0]
    angles = jax.vmap(lambda r: _angle(jnp.broadcast_to(r, rot.shape), rot))(rot)
    steps = jnp.diagonal(angles, offset=1)
    pairs_ok = valid[1:] & valid[:-1]
    rate = jnp.nanmedian(jnp.where(pairs_ok, steps, jnp.nan))
    rate = jnp.where(jnp.isfinite(rate), rate, 0.0)
    gap = jnp.abs(jnp.arange(n)[:, None] - jnp.arange(n)[None, :])
    agree = (angles < 2.0 * threshold + rate * gap) & valid[None, :] & valid[:, None]
    return jnp.sum(agree, axis=1)


def _nearest_anchor(rot: Array, anchor: Array, direction: int) -> tuple[Array, Array]:
    """For every frame, the rotation of the nearest anchor frame before it (``direction``
    -1) or after it (+1), and whether there is one."""
    n = rot.shape[0]
    idx = jnp.arange(n)
    if direction > 0:
        found = jax.lax.cummin(jnp.where(anchor, idx, n)[::-1])[::-1]
        found = jnp.concatenate([found[1:], jnp.full(1, n, found.dtype)])
        ok = found < n
    else:
        found = jax.lax.cummax(jnp.where(anchor, idx, -1))
        found = jnp.concatenate([jnp.full(1, -1, found.dtype), found[:-1]])
        ok = found >= 0
    return rot[jnp.clip(found, 0, n - 1)], ok


def _candidate_rotations(own: Float[Array, "T 3 3"], flips, valid, movable) -> tuple[Array, Array]:
    """[C, T, 3, 3] candidates (own, own x each flip, the nearest earlier and later anchor
    frame's rotation) and [C, T] each candidate's angle to the nearer anchor. Anchors are
    the valid frames that are not themselves movable: a frame of a flipped pair is judged
    against the good frame beyond its partner, not against its partner's flip."""
    anchor = jnp.asarray(valid, bool) & ~jnp.asarray(movable, bool)
    flipped = jnp.einsum("tij,kjl->ktil", own, flips)
    (prev, has_prev), (nxt, has_next) = (
        _nearest_anchor(own, anchor, -1),
        _nearest_anchor(own, anchor, 1),
    )
    rots = jnp.concatenate([own[None], flipped, prev[None], nxt[None]], axis=0)
    to_neighbour = jnp.minimum(
        jnp.where(has_prev, jax.vmap(lambda r: _angle(r, prev))(rots), jnp.inf),
        jnp.where(has_next, jax.vmap(lambda r: _angle(r, nxt))(rots), jnp.inf),
    )
    return rots, to_neighbour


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
    outlier = temporal_outliers(own, data.valid, threshold)
    movable = outlier & ~jnp.asarray(data.frozen, bool)
    # Most windows have no outlier: then the candidates' objective evaluations (six
    # value passes, as much as two solver steps) are skipped (a `lax.cond`; under `vmap`
    # both branches run, as before).
    return jax.lax.cond(
        jnp.any(movable),
        lambda: _judge_candidates(y0, args, margin, threshold, own, base, movable),
        # Zeros derived from the window's values: under shard_map they vary over the batch
        # axis like the other branch's choice.
        lambda: (y0, (0 * movable).astype(jnp.int32)),
    )


def _judge_candidates(y0, args, margin, threshold, own, base, movable):
    """`choose_pose_candidates` for a window with at least one movable outlier."""
    data = args.data
    flips, centre = principal_flips(args.object_sog.means)
    rots, to_neighbour = _candidate_rotations(own, flips, data.valid, movable)
    deltas = so3_log(jnp.einsum("ctij,tkj->ctik", rots, base))
    # Keep the asset centre in place: s R c + t = s R' c + t'.
    shift = y0.object_scale * jnp.einsum("ctij,j->cti", own[None] - rots, centre)
    trans = y0.object_translation[None] + shift

    def with_pose(delta, translation):
        return eqx.tree_at(
            lambda v: (v.object_rotation, v.object_translation), y0, (delta, translation)
        )

    # Only the movable frames take a candidate; their neighbours keep their own pose, so the
    # smoothness terms around a frame price its turn away from them.
    deltas = jnp.where(movable[None, :, None], deltas, y0.object_rotation[None])
    trans = jnp.where(movable[None, :, None], trans, y0.object_translation[None])
    frames = jnp.arange(own.shape[0])

    def smoothness_of(y, t):
        # Frame t's smoothness terms, counting only differences whose other frames keep
        # their pose: next to another outlier (a pair of flips) both would otherwise be
        # judged against each other's candidate.
        alone = data.valid & (~movable | (frames == t))
        return stage3_frame_smoothness(y, eqx.tree_at(lambda a: a.data.valid, args, alone))[t]

    def score(candidate):
        y = with_pose(*candidate)
        return stage3_frame_losses(y, args) + jax.vmap(lambda t: smoothness_of(y, t))(frames)

    losses = jax.lax.map(score, (deltas, trans))
    # Only candidates that agree with a neighbour may replace an outlier's own pose: the
    # image terms alone cannot be trusted to tell a symmetric object's flips apart.
    eligible = (to_neighbour < 2.0 * threshold).at[0].set(True)
    losses = jnp.where(jnp.isnan(losses) | ~eligible, jnp.inf, losses)
    own_loss = losses[0]
    best = jnp.argmin(losses, axis=0)
    gain = own_loss - jnp.min(losses, axis=0)
    better = movable & jnp.isfinite(gain) & (gain > margin)
    choice = jnp.where(better, best, 0).astype(jnp.int32)
    chosen = with_pose(deltas[choice, frames], trans[choice, frames])
    return chosen, choice


def consensus_frame(refined, initial, threshold_deg: float) -> int:
    """Index of the latest frame whose object correction agrees with most frames' (host).

    A frame's correction is its refined rotation times the inverse of its initial one;
    two agree when they are within ``threshold_deg`` of each other. A warm start (the
    sequential mode's next window, the online tracker's next frame) moves new frames by a
    solved frame's correction; taken from a frame whose initial pose was a flip or a jump that
    the candidates replaced, that correction is up to 180 degrees and would turn every later
    frame. The frames that agree with most others carry the correction that the rest of the
    sequence needs; among them the latest is the nearest to the new frames.
    """
    refined = np.asarray(refined, np.float64)
    initial = np.asarray(initial, np.float64)
    corrections = refined @ np.swapaxes(initial, -1, -2)
    relative = corrections[:, None] @ np.swapaxes(corrections[None], -1, -2)
    cos = (np.trace(relative, axis1=-2, axis2=-1) - 1.0) / 2.0
    support = np.sum(cos >= np.cos(np.radians(threshold_deg)), axis=1)
    # argmax takes the first maximum: search from the latest frame backwards.
    return len(support) - 1 - int(np.argmax(support[::-1]))


def agreeing_estimate(estimates, neighbours, threshold_deg: float) -> int:
    """Index of the rotation among ``estimates`` [M,3,3] that agrees with the most of
    ``neighbours`` [K,3,3] (within ``2 threshold_deg``: up to two frames of motion), ties
    going to the smaller median angle (host).

    Parallel mode solves each window on its own, so a frame two windows share can come back
    as a flip from one and its undoing from the other (a window's edge sees one side of the
    frame only); their average is neither. The frame's neighbours in the reconciled sequence
    say which one fits.
    """
    estimates = np.asarray(estimates, np.float64)
    neighbours = np.asarray(neighbours, np.float64)
    if len(neighbours) == 0:
        return 0
    relative = estimates[:, None] @ np.swapaxes(neighbours[None], -1, -2)
    cos = np.clip((np.trace(relative, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.degrees(np.arccos(cos))
    support = np.sum(angle <= 2.0 * threshold_deg, axis=1)
    # lexsort: the last key is the primary one.
    return int(np.lexsort((np.median(angle, axis=1), -support))[0])
