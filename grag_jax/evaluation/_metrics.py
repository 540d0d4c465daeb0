"""Hand-object metrics of the HOLD and ARCTIC protocols, implemented from their definitions.

Units are part of every name: ``_mm`` millimetres, ``_cm`` centimetres, ``_cm2`` squared
centimetres, ``_deg`` degrees, ``_pct`` percent, ``_ms2`` metres per second squared. Inputs are in
metres. Per-frame functions return arrays with NaN where a frame is not scored, so that means are
``nanmean`` over scored frames.
"""

from __future__ import annotations

import numpy as np

from ._chamfer import ChamferResult, chamfer_distance

__all__ = [
    "mpjpe_mm",
    "hand_relative_chamfer",
    "mrrpe_mm",
    "acceleration_error_ms2",
    "contact_deviation_mm",
    "motion_deviation_mm",
    "penetration_depth_mm",
    "rotation_error_deg",
    "translation_error_mm",
    "scale_error_pct",
    "object_chamfer_after_icp",
    "is_success",
    "gt_hand_object_contacts",
    "CDH_FAILURE_THRESHOLD",
]

#: HOLD/GraG: a sequence fails when the hand-relative chamfer distance reaches 1000 cm².
CDH_FAILURE_THRESHOLD = 1000.0


def mpjpe_mm(pred_joints: np.ndarray, gt_joints: np.ndarray, root: int = 0) -> np.ndarray:
    """Root-relative mean per-joint position error per frame, in mm.

    Both joint sets have their own root (the wrist, index 0) subtracted first, as in HOLD and
    ARCTIC. Args: pred_joints, gt_joints [T, J, 3] metres. Returns [T] mm.
    """
    p = np.asarray(pred_joints, dtype=np.float64)
    g = np.asarray(gt_joints, dtype=np.float64)
    if p.shape != g.shape or p.ndim != 3 or p.shape[-1] != 3:
        raise ValueError(f"mpjpe_mm: expected equal [T, J, 3] arrays, got {p.shape} and {g.shape}")
    p = p - p[:, root : root + 1]
    g = g - g[:, root : root + 1]
    return 1000.0 * np.linalg.norm(p - g, axis=-1).mean(axis=-1)


def hand_relative_chamfer(
    pred_object: np.ndarray,
    pred_wrist: np.ndarray,
    gt_object: np.ndarray,
    gt_wrist: np.ndarray,
    *,
    max_points: int = 3000,
    seed: int = 1,
) -> list[ChamferResult]:
    """HOLD's CD_h: per frame, object points minus that side's wrist, then chamfer.

    Args:
        pred_object: [T, N, 3] predicted object points (world or camera frame, metres).
        pred_wrist: [T, 3] predicted wrist joint in the same frame.
        gt_object: [T, M, 3] ground-truth object vertices.
        gt_wrist: [T, 3] ground-truth wrist joint.
        max_points: HOLD draws up to 3000 random points per side (seeded, same subset every frame).
    Returns one ChamferResult per frame (``cd_sq_cm2`` is HOLD's HO3D number).
    """
    po = np.asarray(pred_object, dtype=np.float64)
    go = np.asarray(gt_object, dtype=np.float64)
    rng = np.random.default_rng(seed)
    ip = rng.permutation(po.shape[1])[:max_points]
    ig = rng.permutation(go.shape[1])[:max_points]
    out = []
    for t in range(po.shape[0]):
        a = po[t, ip] - np.asarray(pred_wrist)[t]
        b = go[t, ig] - np.asarray(gt_wrist)[t]
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            nan = float("nan")
            out.append(ChamferResult(nan, nan, nan, nan, nan, nan))
            continue
        out.append(chamfer_distance(a, b))
    return out


def mrrpe_mm(
    pred_hand_root: np.ndarray,
    pred_object_root: np.ndarray,
    gt_hand_root: np.ndarray,
    gt_object_root: np.ndarray,
) -> np.ndarray:
    """ARCTIC's MRRPE hand->object: |(o - h)_pred - (o - h)_gt| per frame, in mm. Inputs [T, 3]."""
    rel_p = np.asarray(pred_object_root) - np.asarray(pred_hand_root)
    rel_g = np.asarray(gt_object_root) - np.asarray(gt_hand_root)
    return 1000.0 * np.linalg.norm(rel_p - rel_g, axis=-1)


def acceleration_error_ms2(pred: np.ndarray, gt: np.ndarray, fps: float) -> np.ndarray:
    """ARCTIC's ACC: mean over points of |a_pred - a_gt|, a = central second difference * fps^2.

    Args: pred, gt [T, P, 3] (root-relative hand vertices, or [T, 1, 3] object roots, metres);
    fps: frame rate. Returns [T] m/s^2 with NaN at the first and last frame.
    """
    p = np.asarray(pred, dtype=np.float64)
    g = np.asarray(gt, dtype=np.float64)
    if p.shape != g.shape or p.ndim != 3:
        raise ValueError(
            f"acceleration_error_ms2: expected equal [T, P, 3], got {p.shape}, {g.shape}"
        )
    out = np.full(p.shape[0], np.nan)
    if p.shape[0] < 3:
        return out
    h2 = (1.0 / fps) ** 2
    ap = (p[:-2] - 2 * p[1:-1] + p[2:]) / h2
    ag = (g[:-2] - 2 * g[1:-1] + g[2:]) / h2
    out[1:-1] = np.linalg.norm(ap - ag, axis=-1).mean(axis=-1)
    return out


def gt_hand_object_contacts(
    gt_hand_vertices: np.ndarray, gt_object_vertices: np.ndarray, *, threshold: float = 3e-3
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame and hand vertex: distance to the nearest GT object vertex and its index.

    Returns (dist [T, V], idx [T, V], contact [T, V] bool = dist < threshold), ARCTIC's
    ``dist.ro`` / ``idx.ro`` with its 3 mm contact threshold.
    """
    from scipy.spatial import cKDTree  # imported here: see _chamfer.nearest_distances

    hv = np.asarray(gt_hand_vertices, dtype=np.float64)
    ov = np.asarray(gt_object_vertices, dtype=np.float64)
    dist = np.empty(hv.shape[:2])
    idx = np.empty(hv.shape[:2], dtype=np.int64)
    for t in range(hv.shape[0]):
        dist[t], idx[t] = cKDTree(ov[t]).query(hv[t], k=1)
    return dist, idx, dist < threshold


def contact_deviation_mm(
    pred_hand_vertices: np.ndarray,
    pred_object_vertices: np.ndarray,
    gt_idx: np.ndarray,
    gt_contact: np.ndarray,
) -> np.ndarray:
    """ARCTIC's CDev: mean |o_pred[idx_gt(i)] - h_pred[i]| over GT contact vertices i, per frame.

    The predicted object vertices must be in correspondence with the ground-truth ones (same
    topology). Frames without GT contact are NaN. Returns [T] mm.
    """
    hv = np.asarray(pred_hand_vertices, dtype=np.float64)
    ov = np.asarray(pred_object_vertices, dtype=np.float64)
    out = np.full(hv.shape[0], np.nan)
    for t in range(hv.shape[0]):
        c = np.asarray(gt_contact[t], dtype=bool)
        if not c.any():
            continue
        d = np.linalg.norm(ov[t, np.asarray(gt_idx[t])[c]] - hv[t, c], axis=-1)
        out[t] = 1000.0 * d.mean()
    return out


def _contact_windows(
    contact: np.ndarray,
    idx: np.ndarray,
    canonical_object: np.ndarray,
    *,
    min_frames: int,
    slide_threshold: float,
) -> list[tuple[int, int, int, int]]:
    """Windows (start, end inclusive, hand vertex, object vertex) of stable contact (ARCTIC)."""
    num_frames = contact.shape[0]
    windows = []
    candidates = np.nonzero(contact.sum(axis=0) >= min_frames)[0]
    for v in candidates:
        col = np.concatenate([[False], contact[:, v], [False]]).astype(np.int8)
        starts = np.nonzero(np.diff(col) == 1)[0]
        ends = np.nonzero(np.diff(col) == -1)[0] - 1
        for s, e in zip(starts, ends, strict=True):
            if e - s + 1 < min_frames or e >= num_frames:
                continue
            js = idx[s : e + 1, v]
            pts = canonical_object[js]
            # A finger sliding along the surface matches far-apart object vertices: skip it.
            pd = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
            iu = np.triu_indices(len(js), k=1)
            if len(iu[0]) and pd[iu].mean() > slide_threshold:
                continue
            vals, counts = np.unique(js, return_counts=True)
            windows.append((int(s), int(e), int(v), int(vals[np.argmax(counts)])))
    return windows


def motion_deviation_mm(
    pred_hand_vertices: np.ndarray,
    pred_object_vertices: np.ndarray,
    gt_idx: np.ndarray,
    gt_contact: np.ndarray,
    canonical_object: np.ndarray,
    *,
    min_frames: int = 15,
    slide_threshold: float = 3e-3,
) -> np.ndarray:
    """ARCTIC's MDev: in GT windows of >= ``min_frames`` frames of stable contact between hand
    vertex i and object vertex j, the mean over consecutive frames of |dh_i - do_j|, where d is
    the frame-to-frame displacement of the predicted vertices. Returns one value per window, mm
    (empty when the ground truth has no such window).
    """
    hv = np.asarray(pred_hand_vertices, dtype=np.float64)
    ov = np.asarray(pred_object_vertices, dtype=np.float64)
    windows = _contact_windows(
        np.asarray(gt_contact, dtype=bool),
        np.asarray(gt_idx),
        np.asarray(canonical_object, dtype=np.float64),
        min_frames=min_frames,
        slide_threshold=slide_threshold,
    )
    out = []
    for s, e, i, j in windows:
        dh = np.diff(hv[s : e + 1, i], axis=0)
        do = np.diff(ov[s : e + 1, j], axis=0)
        out.append(1000.0 * np.linalg.norm(dh - do, axis=-1).mean())
    return np.asarray(out, dtype=np.float64)


def penetration_depth_mm(
    hand_vertices: np.ndarray,
    object_R: np.ndarray,
    object_t: np.ndarray,
    object_scale: float,
    object_sdf,
) -> np.ndarray:
    """How deep the hand sinks into the object: per frame, max(0, -min_v phi(v)) in mm.

    The penetration depth of grasp-synthesis and hand-object papers (the deepest hand vertex
    inside the object), the physical-plausibility side that CD_h and CDev do not see: a hand
    can be placed well relative to the object with its fingers through it.

    Args:
        hand_vertices: [T, V, 3] world coordinates.
        object_R, object_t: [T, 3, 3], [T, 3]: the object pose, x_world = s R x + t.
        object_scale: the object's scale s.
        object_sdf: callable, signed distance (positive outside) of points [..., 3] in the
            object's own coordinates, e.g. ``grag_jax.synth.MeshSDF`` of its mesh.
    Returns [T] mm (0 for a frame without penetration).
    """
    hv = np.asarray(hand_vertices, dtype=np.float64)
    rel = hv - np.asarray(object_t, dtype=np.float64)[:, None]
    # x = R^T (v - t) / s, row-wise: (v - t) R / s.
    local = np.einsum("tpi,tij->tpj", rel, np.asarray(object_R, dtype=np.float64)) / object_scale
    phi = object_scale * np.asarray(object_sdf(local))
    return 1000.0 * np.maximum(-phi.min(axis=-1), 0.0)


def rotation_error_deg(pred_r: np.ndarray, gt_r: np.ndarray) -> np.ndarray:
    """Geodesic angle between rotation matrices [..., 3, 3], in degrees."""
    rel = np.swapaxes(np.asarray(pred_r), -1, -2) @ np.asarray(gt_r)
    cos = (np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def translation_error_mm(pred_t: np.ndarray, gt_t: np.ndarray) -> np.ndarray:
    """Euclidean distance between translations [..., 3] (metres), in mm."""
    return 1000.0 * np.linalg.norm(np.asarray(pred_t) - np.asarray(gt_t), axis=-1)


def scale_error_pct(pred_s: float, gt_s: float) -> float:
    """Relative scale error |s_pred / s_gt - 1| in percent."""
    return 100.0 * abs(float(pred_s) / float(gt_s) - 1.0)


def object_chamfer_after_icp(
    pred_points: np.ndarray, gt_points: np.ndarray, *, seed: int = 0, **icp_kwargs
) -> ChamferResult:
    """HOLD's object CD/F5/F10: align the prediction to the GT by similarity ICP, then chamfer.

    Args: pred_points [N, 3] and gt_points [M, 3] of frame 0 (metres, any common frame).
    """
    from ._icp import icp_similarity

    alignment = icp_similarity(pred_points, gt_points, seed=seed, **icp_kwargs)
    return chamfer_distance(alignment.apply(pred_points), gt_points)


def is_success(cd_h_per_frame: np.ndarray, *, threshold: float = CDH_FAILURE_THRESHOLD) -> bool:
    """A sequence succeeds when it has a finite result whose mean CD_h stays below ``threshold``.

    The CD_h used is HOLD's squared variant (the number in its and GraG's tables, in cm^2).
    """
    cdh = np.asarray(cd_h_per_frame, dtype=np.float64)
    if cdh.size == 0 or not np.all(np.isfinite(cdh)):
        return False
    return bool(np.mean(cdh) < threshold)
