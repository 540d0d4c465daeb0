"""Stage 2 post-processing: the quaternion consistency check that undoes orientation flips.

Per-frame layout estimates of a (near-)symmetric or heavily occluded object can flip: for a
few frames the estimated rotation is the true one composed with a half-turn about one of the
object's own axes, ``R_t F`` with ``F`` in ``{Rx(pi), Ry(pi), Rz(pi)}``. Those three half-turns
and the identity form a group (the Klein four-group: they commute and ``Fx Fy = Fz``), so any
chain of such flips is again one of them.

`fix_orientation_flips` walks the trajectory and, at each frame, picks the element g_t of the
group that brings ``R_t g_t`` closest to the corrected previous frame; the identity is kept
unless the raw jump exceeds ``threshold_deg`` (normal motion between frames at 10 fps is far
below a quarter turn, a flip is a half turn). The corrected trajectory is then consistent, but
only up to one global element of the group (the walk trusts frame 0); the global element is
chosen so that as many frames as possible keep their original rotation, i.e. the flipped
frames are the minority ("out-of-order") ones. An injected flip ``R_t F`` is undone exactly,
because ``F F = I``.

`align_quaternion_signs` is the sign part of the check: q and -q are the same rotation, and
choosing the sign nearest to the previous frame makes quaternion trajectories continuous
(needed before interpolating or differencing them).

The flip only changes the rotation: object poses are ``X_w = s R x + t`` about the object's
local origin, so translations are left as they are.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ..geometry import matrix_to_quat, quat_to_matrix

__all__ = [
    "FLIP_GROUP",
    "align_quaternion_signs",
    "fix_orientation_flips",
    "fix_quaternion_flips",
]

#: Identity and half-turns about the object's x, y and z axes (the Klein four-group).
FLIP_GROUP = (
    ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0)),
    ((-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0)),
    ((-1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
)


def align_quaternion_signs(quat: Float[ArrayLike, "frames 4"]) -> Float[Array, "frames 4"]:
    """Flip quaternion signs so consecutive quaternions have a non-negative dot product."""
    quat = jnp.asarray(quat)

    def step(prev, q):
        q = jnp.where(jnp.dot(prev, q) < 0.0, -q, q)
        return q, q

    _, out = jax.lax.scan(step, quat[0], quat)
    return out


def fix_orientation_flips(
    rotations: Float[ArrayLike, "frames 3 3"], *, threshold_deg: float = 90.0
) -> tuple[Float[Array, "frames 3 3"], Int[Array, " frames"], Bool[Array, " frames"]]:
    """Undo half-turn flips about the object's own axes in a rotation trajectory.

    Args:
        rotations: per-frame object-to-world rotations ``R_t``.
        threshold_deg: a frame is compared with its flipped versions only when its rotation
            differs from the corrected previous frame by more than this angle.

    Returns:
        ``(corrected, correction, flipped)``: ``corrected[t] = rotations[t] @ FLIP_GROUP[g_t]``,
        the index ``g_t`` in `FLIP_GROUP` applied to each frame, and ``g_t != 0``.
    """
    rot = jnp.asarray(rotations)
    if rot.ndim != 3 or rot.shape[1:] != (3, 3):
        raise ValueError(f"rotations must be [frames, 3, 3], got shape {rot.shape}")
    group = jnp.asarray(FLIP_GROUP, dtype=rot.dtype)
    # tr(A^T B) = 1 + 2 cos(angle between A and B); compare traces, no arccos needed.
    min_trace = 1.0 + 2.0 * jnp.cos(jnp.deg2rad(threshold_deg))

    def step(prev, r):
        candidates = r[None] @ group  # [4, 3, 3]
        traces = jnp.einsum("ij,gij->g", prev, candidates)
        best = jnp.argmax(traces)
        choice = jnp.where(traces[0] >= min_trace, 0, best)
        return candidates[choice], choice

    first = rot[0]
    _, chain = jax.lax.scan(step, first, rot[1:])
    chain = jnp.concatenate([jnp.zeros(1, chain.dtype), chain])
    # Relative to frame 0 each frame got g_t; re-anchor by the most common g_t so the majority
    # of frames stay as they were: final g = g_t * g_mode (self-inverse group).
    counts = jnp.sum(chain[:, None] == jnp.arange(4)[None, :], axis=0)
    mode = jnp.argmax(counts)
    # With the indices identity 0, x 1, y 2, z 3 the group product is g_i g_j = g_(i xor j).
    correction = jnp.bitwise_xor(chain, mode.astype(chain.dtype))
    corrected = rot @ group[correction]
    return corrected, correction, correction != 0


def fix_quaternion_flips(
    quat: Float[ArrayLike, "frames 4"], *, threshold_deg: float = 90.0
) -> tuple[Float[Array, "frames 4"], Bool[Array, " frames"]]:
    """`fix_orientation_flips` on (w, x, y, z) quaternions, with continuous signs on output."""
    quat = jnp.asarray(quat)
    corrected, _, flipped = fix_orientation_flips(quat_to_matrix(quat), threshold_deg=threshold_deg)
    out = matrix_to_quat(corrected)
    # Keep the caller's sign at frame 0, then make the signs continuous.
    out = out.at[0].set(jnp.where(jnp.dot(out[0], quat[0]) < 0.0, -out[0], out[0]))
    return align_quaternion_signs(out), flipped
