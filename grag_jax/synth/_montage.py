"""A montage image of a sequence: frames with mask outlines and 2D joints drawn on them."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

__all__ = ["draw_frame", "sequence_montage"]

_FINGER_COLORS = [(255, 80, 80), (255, 200, 0), (80, 220, 80), (0, 180, 255), (200, 80, 255)]


def draw_frame(
    rgb: np.ndarray,
    object_mask: np.ndarray,
    hand_mask: np.ndarray,
    joints2d: np.ndarray | None = None,
    conf: np.ndarray | None = None,
    *,
    label: str | None = None,
    tint: float = 0.25,
) -> np.ndarray:
    """RGB with tinted masks (object green, hand blue), their outlines and the 2D skeleton."""
    img = rgb.astype(np.float32).copy()
    for mask, col in ((object_mask, (0, 255, 0)), (hand_mask, (60, 120, 255))):
        m = mask.astype(bool)
        img[m] = (1 - tint) * img[m] + tint * np.asarray(col, np.float32)
    img = img.clip(0, 255).astype(np.uint8)
    for mask, col in ((object_mask, (0, 255, 0)), (hand_mask, (60, 120, 255))):
        contours, _ = cv2.findContours(
            mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE
        )
        cv2.drawContours(img, contours, -1, col, 1, cv2.LINE_AA)
    if joints2d is not None:
        from ..hand import HAND_BONES

        ok = np.ones(len(joints2d), bool) if conf is None else np.asarray(conf) > 0
        pts = np.round(np.asarray(joints2d)).astype(int)
        scale = max(1, img.shape[1] // 320)
        for a, b in HAND_BONES:
            if ok[a] and ok[b]:
                f = (b - 1) // 4
                cv2.line(img, tuple(pts[a]), tuple(pts[b]), _FINGER_COLORS[f], scale, cv2.LINE_AA)
        for j in range(len(pts)):
            if ok[j]:
                cv2.circle(img, tuple(pts[j]), scale + 1, (255, 255, 255), -1, cv2.LINE_AA)
    if label:
        cv2.putText(
            img, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA
        )
    return img


def sequence_montage(
    sequence: str | Path,
    out_png: str | Path,
    *,
    num_frames: int = 8,
    columns: int = 4,
    tile_width: int = 400,
    use_ground_truth_joints: bool = False,
) -> Path:
    """Write a grid of ``num_frames`` evenly spaced frames of ``sequence`` to ``out_png``.

    Joints drawn are the detected 2D joints in ``joints2d.npz`` (with their dropouts), or with
    ``use_ground_truth_joints`` the exact projections of the ground-truth 3D joints.
    """
    from ..formats import open_sequence

    reader = open_sequence(sequence)
    n = reader.num_frames
    idx = np.unique(np.linspace(0, n - 1, min(num_frames, n)).round().astype(int))
    gt_uv = None
    if use_ground_truth_joints:
        obs = np.load(Path(sequence) / "gt" / "observations.npz")
        gt_uv = obs["joints2d"]
    tiles = []
    for i in idx:
        fb = reader.frames(int(i), 1)
        uv = gt_uv[i] if gt_uv is not None else fb.joints2d[0]
        conf = None if gt_uv is not None else fb.joints2d_conf[0]
        tile = draw_frame(
            fb.rgb[0],
            fb.object_mask[0],
            fb.hand_mask[0],
            uv,
            conf,
            label=f"frame {i}  contact {int(fb.contact[0])}",
        )
        h = int(round(tile.shape[0] * tile_width / tile.shape[1]))
        tiles.append(cv2.resize(tile, (tile_width, h), interpolation=cv2.INTER_AREA))
    rows = []
    for r in range(0, len(tiles), columns):
        row = tiles[r : r + columns]
        while len(row) < columns:
            row.append(np.zeros_like(tiles[0]))
        rows.append(np.concatenate(row, axis=1))
    grid = np.concatenate(rows, axis=0)
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out_png), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR))
    return out_png
