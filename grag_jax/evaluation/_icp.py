"""Similarity ICP (rotation, translation, one scale) with deterministic rotation restarts.

HOLD aligns the predicted object mesh to the ground truth on frame 0 with Open3D's point-to-point
ICP *with scaling* (1 cm correspondence threshold) started from the identity and from many RANSAC
(FPFH) initialisations, and keeps the alignment with the lowest chamfer distance. Open3D is not a
dependency here, so the RANSAC stage is replaced by a fixed set of starting rotations: the 24
rotations of the cube group (which cover every axis permutation and flip a symmetric object can be
confused by) plus seeded random rotations. Each start runs ICP with a correspondence threshold
that shrinks from the object size down to 1 cm; every iteration solves the similarity exactly with
Umeyama's closed form.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ._chamfer import chamfer_distance

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

__all__ = ["SimilarityAlignment", "umeyama", "icp_similarity", "cube_rotations"]


@dataclass(frozen=True)
class SimilarityAlignment:
    """x_aligned = scale * x @ rotation.T + translation (maps source into the target frame)."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    cd_sq_cm2: float

    def apply(self, points: np.ndarray) -> np.ndarray:
        return self.scale * np.asarray(points) @ self.rotation.T + self.translation


def umeyama(
    source: np.ndarray, target: np.ndarray, *, with_scale: bool = True
) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity (s, R, t) minimising sum |s R source_i + t - target_i|^2.

    Umeyama, "Least-squares estimation of transformation parameters between two point patterns",
    TPAMI 1991. Reflections are excluded (det R = +1).
    """
    src = np.asarray(source, dtype=np.float64)
    dst = np.asarray(target, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3 or len(src) < 3:
        raise ValueError(f"umeyama: expected two [N>=3, 3] arrays, got {src.shape}, {dst.shape}")
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    u, d, vt = np.linalg.svd(cov)
    sign = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2] = -1.0
    rot = u @ np.diag(sign) @ vt
    var_s = np.mean(np.sum(xs**2, axis=1))
    scale = float(np.sum(d * sign) / var_s) if with_scale and var_s > 0 else 1.0
    trans = mu_d - scale * rot @ mu_s
    return scale, rot, trans


def cube_rotations() -> np.ndarray:
    """The 24 proper rotations of the cube (signed axis permutations with det +1), [24, 3, 3]."""
    mats = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[np.arange(3), perm] = signs
            if np.linalg.det(m) > 0:
                mats.append(m)
    return np.stack(mats)


def _random_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def _icp_from(
    src: np.ndarray,
    tree: cKDTree,
    tgt: np.ndarray,
    rot0: np.ndarray,
    thresholds: np.ndarray,
) -> tuple[float, np.ndarray, np.ndarray]:
    scale, rot, trans = 1.0, rot0, np.zeros(3)
    for thr in thresholds:
        moved = scale * src @ rot.T + trans
        d, idx = tree.query(moved, k=1)
        keep = d < thr
        if keep.sum() < 10:
            continue
        scale, rot, trans = umeyama(src[keep], tgt[idx[keep]])
    return scale, rot, trans


def icp_similarity(
    source: np.ndarray,
    target: np.ndarray,
    *,
    threshold: float = 0.01,
    num_random_starts: int = 8,
    iterations: int = 30,
    max_points: int = 1000,
    seed: int = 0,
) -> SimilarityAlignment:
    """Align ``source`` to ``target`` (both [N, 3], metres) by ICP with one scale.

    Both sets are first centred on their vertex means (as HOLD does); the returned transform maps
    the *uncentred* source onto the *uncentred* target. ICP runs on up to ``max_points`` points
    per side (seeded subsample, HOLD samples 1000); the best start is chosen by the squared chamfer
    distance of all source points against all target points.

    Args:
        source: predicted points [N, 3] (metres).
        target: ground-truth points [M, 3] (metres).
        threshold: final correspondence distance (metres); HOLD uses 1 cm.
        num_random_starts: seeded random rotations tried besides the 24 cube rotations.
        iterations: ICP iterations per start (threshold shrinks geometrically to ``threshold``).
        max_points: points per side used inside ICP.
        seed: seed of the subsample and of the random starts.
    """
    src_full = np.asarray(source, dtype=np.float64).reshape(-1, 3)
    tgt_full = np.asarray(target, dtype=np.float64).reshape(-1, 3)
    if len(src_full) < 3 or len(tgt_full) < 3:
        raise ValueError("icp_similarity: source and target need at least 3 points each")
    rng = np.random.default_rng(seed)
    c_src, c_tgt = src_full.mean(0), tgt_full.mean(0)
    src_c, tgt_c = src_full - c_src, tgt_full - c_tgt
    src = src_c[rng.permutation(len(src_c))[:max_points]]
    tgt = tgt_c[rng.permutation(len(tgt_c))[:max_points]]
    from scipy.spatial import cKDTree  # imported here: see _chamfer.nearest_distances

    tree = cKDTree(tgt)
    extent = float(np.max(np.linalg.norm(tgt, axis=1)))
    start_thr = max(2.0 * extent, threshold)
    # Shrinking threshold, then a few iterations at the final one to converge.
    thresholds = np.concatenate(
        [np.geomspace(start_thr, threshold, iterations), np.full(10, threshold)]
    )
    starts = np.concatenate([cube_rotations(), _random_rotations(num_random_starts, rng)])
    # The centred inputs themselves are a candidate (HOLD also keeps its identity-start result),
    # so identical shapes score exactly zero.
    best = SimilarityAlignment(
        1.0, np.eye(3), c_tgt - c_src, chamfer_distance(src_c, tgt_c).cd_sq_cm2
    )
    for rot0 in starts:
        s, r, t = _icp_from(src, tree, tgt, rot0, thresholds)
        aligned = s * src_c @ r.T + t
        cd = chamfer_distance(aligned, tgt_c).cd_sq_cm2
        if cd < best.cd_sq_cm2:
            # Undo the centring: x -> s R (x - c_src) + t + c_tgt.
            best = SimilarityAlignment(s, r, t + c_tgt - s * r @ c_src, cd)
    return best
