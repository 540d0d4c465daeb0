"""A montage image of a sequence: frames with mask outlines and 2D joints drawn on them."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

__all__ = ["draw_frame", "sequence_montage"]

_FINGER_COLORS = [(255, 80, 80), (255, 200, 0), (80, 220, 80), (0, 180, 255), (200, 80, 255)]


#: Tint and outline colours of the object's mask and of each hand's (``hand_mask`` first).
_OBJECT_COLOR, _HAND_COLORS = (0, 255, 0), ((60, 120, 255), (255, 150, 40))


def draw_frame(
    rgb: np.ndarray,
    object_mask: np.ndarray,
    hand_mask: np.ndarray,
    joints2d: np.ndarray | None = None,
    conf: np.ndarray | None = None,
    *,
    label: str | None = None,
    tint: float = 0.25,
    other_hand: tuple[np.ndarray, np.ndarray | None, np.ndarray | None] | None = None,
) -> np.ndarray:
    """RGB with tinted masks (object green, hand blue), their outlines and the 2D skeleton.

    ``other_hand``: a second hand's (mask, joints2d, conf), its mask drawn in orange.
    """
    hands = [(hand_mask, joints2d, conf)] + ([other_hand] if other_hand is not None else [])
    masks = [(object_mask, _OBJECT_COLOR)] + [
        (h[0], col) for h, col in zip(hands, _HAND_COLORS, strict=False)
    ]
    img = rgb.astype(np.float32).copy()
    for mask, col in masks:
        m = mask.astype(bool)
        img[m] = (1 - tint) * img[m] + tint * np.asarray(col, np.float32)
    img = img.clip(0, 255).astype(np.uint8)
    for mask, col in masks:
        contours, _ = cv2.findContours(
            mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE
        )
        cv2.drawContours(img, contours, -1, col, 1, cv2.LINE_AA)
    for _, uv, c in hands:
        if uv is not None:
            _draw_skeleton(img, uv, c)
    if label:
        cv2.putText(
            img, label, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA
        )
    return img


def _draw_skeleton(img: np.ndarray, joints2d: np.ndarray, conf: np.ndarray | None) -> None:
    """The 21-joint skeleton (bones coloured per finger), in place; joints with conf 0 left out."""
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
    ``use_ground_truth_joints`` the exact projections of the ground-truth 3D joints. A two-hand
    sequence draws both hands (``hand_side``'s mask blue, the other's orange) and labels each
    hand's observed contact flag.
    """
    from ..formats import open_sequence

    reader = open_sequence(sequence)
    n = reader.num_frames
    idx = np.unique(np.linspace(0, n - 1, min(num_frames, n)).round().astype(int))
    sides = [reader.meta.hand_side] + [s for s in reader.hands if s != reader.meta.hand_side]
    views = [reader.hand_view(side) if len(sides) > 1 else reader for side in sides]
    gt_uv = None
    if use_ground_truth_joints:
        obs = np.load(Path(sequence) / "gt" / "observations.npz")
        keys = [f"{side}_joints2d" if len(sides) > 1 else "joints2d" for side in sides]
        gt_uv = [obs[key] for key in keys]
    tiles = []
    for i in idx:
        hands, contact = [], []
        for k, view in enumerate(views):
            fb = view.frames(int(i), 1)
            uv = gt_uv[k][i] if gt_uv is not None else fb.joints2d[0]
            conf = None if gt_uv is not None else fb.joints2d_conf[0]
            hands.append((fb.hand_mask[0], uv, conf))
            contact.append(int(fb.contact[0]))
        flags = (
            f"contact {contact[0]}"
            if len(sides) == 1
            else "  ".join(f"{side[0].upper()}{c}" for side, c in zip(sides, contact, strict=True))
        )
        tile = draw_frame(
            fb.rgb[0],
            fb.object_mask[0],
            *hands[0],
            label=f"frame {i}  {flags}",
            other_hand=hands[1] if len(hands) > 1 else None,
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
