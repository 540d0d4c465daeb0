"""The hand's signed distance as a smooth union of per-bone capsules.

The exact signed distance of a skinned mesh is expensive and non-smooth; the penetration and
contact losses only need a differentiable inside/outside measure of a few millimetres'
accuracy. Every bone (three per finger, four side by side across the palm from a wrist line
to the knuckles) becomes a capsule whose radius is the skinning-weighted mean distance of the posed
vertices to the bone. The SDF is the log-sum-exp smooth minimum of the capsule distances:
negative inside, positive outside, at most ``smoothness * log(#capsules)`` below the hard
minimum, differentiable in both the query points and the hand parameters, and finite
everywhere (degenerate zero-length capsules and points on a bone axis included).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._model import FINGER_JOINTS, JOINTS21_FROM_16_PLUS_TIPS, HandModel, HandOutput


class Capsules(eqx.Module):
    """Capsules ``{x : dist(x, segment(start, end)) <= radius}``; leading batch axes allowed."""

    start: Float[Array, "*batch C 3"]
    end: Float[Array, "*batch C 3"]
    radius: Float[Array, "*batch C"]


def _native_to_21() -> np.ndarray:
    where = np.zeros(21, dtype=np.int64)
    for out_idx, src in enumerate(JOINTS21_FROM_16_PLUS_TIPS):
        where[src] = out_idx
    return where  # index in the 21 list of native joint j (j < 16) or tip 16 + finger


_N21 = _native_to_21()
#: (start joint, end joint, skinning column) in the 21-joint list, then palm bones.
_FINGER_BONES = tuple(
    (int(_N21[a]), int(_N21[b]), col)
    for finger, chain in enumerate(FINGER_JOINTS)
    for a, b, col in zip(chain, chain[1:] + (16 + finger,), chain, strict=True)
)
_PALM_BONES = tuple((0, int(_N21[j]), 0) for j in (1, 4, 10, 7))  # wrist -> index..pinky MCP
#: (start joint, end joint, skinning column) of every capsule: finger bones, then palm bones.
CAPSULE_BONES = _FINGER_BONES + _PALM_BONES
_PALM_BASE_SPREAD = 0.6
_TIP_CAPSULES = np.array([b[1] in (4, 8, 12, 16, 20) for b in CAPSULE_BONES])


def _safe_norm(x: Array, axis: int = -1) -> Array:
    sq = jnp.sum(x * x, axis=axis)
    tiny = jnp.finfo(sq.dtype).eps ** 2
    ok = sq > tiny
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def segment_distance(
    points: Float[ArrayLike, "*batch 3"],
    start: Float[ArrayLike, "*batch 3"],
    end: Float[ArrayLike, "*batch 3"],
) -> Float[Array, "*batch"]:
    """Euclidean distance from points to segments (broadcasting), finite for zero length.

    Written per coordinate: with ``points [P, 1, 3]`` against ``start, end [1, C, 3]`` every
    intermediate is a plain ``[P, C]`` array (and the segment quantities ``[1, C]``), which
    XLA's CPU backend runs several times faster than ``[P, C, 3]`` arrays reduced over their
    minor axis.
    """
    points, start, end = jnp.asarray(points), jnp.asarray(start), jnp.asarray(end)
    p = [points[..., i] for i in range(3)]
    a = [start[..., i] for i in range(3)]
    ab = [end[..., i] - a[i] for i in range(3)]
    denom = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2]
    ok = denom > jnp.finfo(denom.dtype).eps ** 2
    inv = jnp.where(ok, 1.0 / jnp.where(ok, denom, 1.0), 0.0)
    rel = [p[i] - a[i] for i in range(3)]
    t = jnp.clip((rel[0] * ab[0] + rel[1] * ab[1] + rel[2] * ab[2]) * inv, 0.0, 1.0)
    off = [rel[i] - t * ab[i] for i in range(3)]
    sq = off[0] * off[0] + off[1] * off[1] + off[2] * off[2]
    tiny = jnp.finfo(sq.dtype).eps ** 2
    has = sq > tiny
    return jnp.where(has, jnp.sqrt(jnp.where(has, sq, 1.0)), 0.0)


def _capsules_single(model: HandModel, vertices: Array, joints: Array) -> Capsules:
    idx = np.asarray(CAPSULE_BONES)
    start = joints[idx[:, 0]]
    end = joints[idx[:, 1]]
    # Palm capsules run from a wrist line (the knuckle line contracted towards the wrist)
    # to each knuckle, so four nearly parallel capsules tile the flat palm.
    palm = np.flatnonzero(idx[:, 2] == 0)
    knuckles = end[palm]
    middle = joints[9]
    start = start.at[palm].set(joints[0] + _PALM_BASE_SPREAD * (knuckles - middle))
    # Capsules along the major axis, vertices along the minor one: [C, V] arrays vectorise
    # over the vertices.
    weights = model.weights.astype(vertices.dtype).T[idx[:, 2]]  # [C, V]
    dist = segment_distance(vertices[None], start[:, None], end[:, None])  # [C, V]
    # Wrist-skinned vertices belong to the nearest of the four palm capsules only.
    nearest = jnp.argmin(jax.lax.stop_gradient(dist[palm]), axis=0)
    palm_mask = jax.nn.one_hot(nearest, len(palm), dtype=vertices.dtype, axis=0)
    weights = weights.at[palm].multiply(palm_mask)
    w2 = weights * weights
    radius = jnp.sum(w2 * dist, axis=1) / (jnp.sum(w2, axis=1) + 1e-12)
    # A fingertip capsule ends one radius short of the fingertip vertex (the skin surface).
    direction = end - start
    length = _safe_norm(direction)
    unit = direction / jnp.where(length > 0, length, 1.0)[:, None]
    shorten = jnp.minimum(radius, length)
    end = jnp.where(_TIP_CAPSULES[:, None], end - shorten[:, None] * unit, end)
    return Capsules(start=start, end=end, radius=radius)


def hand_capsules(model: HandModel, output: HandOutput) -> Capsules:
    """Per-bone capsules of a posed hand (batched over any leading axes of ``output``)."""
    fn = lambda v, j: _capsules_single(model, v, j)
    for _ in range(output.vertices.ndim - 2):
        fn = jax.vmap(fn)
    return fn(output.vertices, output.joints)


def _sdf_flat(capsules: Capsules, points: Array, smoothness: float) -> Array:
    # [C, P]: the capsules along the major axis, so the points vectorise.
    d = segment_distance(points[None], capsules.start[:, None], capsules.end[:, None])
    d = d - capsules.radius[:, None]
    k = smoothness
    if k <= 0:
        return jnp.min(d, axis=0)
    return -k * jax.nn.logsumexp(-d / k, axis=0)


def hand_sdf(
    capsules: Capsules, points: Float[ArrayLike, "*batch 3"], *, smoothness: float = 1e-3
) -> Float[Array, "*batch"]:
    """Signed distance (metres) of ``points`` to the hand: negative inside.

    Unbatched capsules accept points of any shape ``[..., 3]``. Capsules with leading batch
    axes (e.g. frames ``[T, C]``) take points ``[T, ..., 3]`` with the same leading axes.
    ``smoothness`` is the log-sum-exp temperature in metres (0 gives the hard minimum).
    """
    points = jnp.asarray(points)
    batch = capsules.radius.ndim - 1

    def single(caps: Capsules, pts: Array) -> Array:
        flat = pts.reshape(-1, 3)
        return _sdf_flat(caps, flat, smoothness).reshape(pts.shape[:-1])

    fn = single
    for _ in range(batch):
        fn = jax.vmap(fn)
    return fn(capsules, points)
