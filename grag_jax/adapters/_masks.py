"""Segmentation masks: one binary PNG per frame and class (SAM 3), or HOLD's label images.

Binary masks: any non-zero pixel is foreground (so 0/1 and 0/255 files both work; in colour
files a pixel non-zero in any channel). HOLD label images are greyscale with background 0,
object 50, right hand 150 and left hand 250 (HOLD's ``SEGM_IDS``). Masks of another size than
the frames are resized by nearest neighbour with pixel centres aligned.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..formats import HOLD_LABELS
from ._frames import AdapterError, list_images, resize_nearest

__all__ = ["read_label_hand_masks", "read_label_masks", "read_mask_folder"]


def _read_gray(path: Path, *, binary: bool) -> np.ndarray:
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise AdapterError(f"{path}: not a readable mask image")
    if image.ndim == 3:
        colour = image[..., :3]
        if binary:
            return colour.max(axis=-1)  # foreground in any colour channel
        if not (
            np.array_equal(colour[..., 0], colour[..., 1])
            and np.array_equal(colour[..., 0], colour[..., 2])
        ):
            raise AdapterError(f"{path}: label image has differing colour channels")
        image = colour[..., 0]
    return image


def read_mask_folder(folder: str | Path, *, size: tuple[int, int] | None = None) -> np.ndarray:
    """(N, H, W) bool from a folder of binary mask images (natural file order).

    ``size = (H, W)`` resizes masks of another size by centre-aligned nearest neighbour.
    """
    masks = []
    for path in list_images(folder):
        m = _read_gray(path, binary=True) > 0
        if size is not None:
            m = resize_nearest(m, *size)
        masks.append(m)
    shapes = {m.shape for m in masks}
    if len(shapes) != 1:
        raise AdapterError(f"{folder}: masks differ in size: {sorted(shapes)[:3]}")
    return np.stack(masks)


def read_label_hand_masks(
    folder: str | Path,
    *,
    hands: Sequence[str] = ("left", "right"),
    size: tuple[int, int] | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The object mask and ``{side: hand mask}`` for ``hands`` (each (N, H, W) bool) from a
    folder of HOLD label images (right hand 150, left hand 250)."""
    bad = [side for side in hands if side not in ("right", "left")]
    if bad or not hands:
        raise AdapterError(f"hand sides must be 'right' or 'left', got {list(hands)!r}")
    objects, per_hand = [], {side: [] for side in hands}
    allowed = np.array(sorted(HOLD_LABELS.values()))
    for path in list_images(folder):
        labels = _read_gray(path, binary=False)
        extra = np.setdiff1d(np.unique(labels), allowed)
        if extra.size:
            raise AdapterError(
                f"{path}: label values {extra[:8].tolist()} are not HOLD's {allowed.tolist()} "
                "(background 0, object 50, right hand 150, left hand 250)"
            )
        if size is not None:
            labels = resize_nearest(labels, *size)
        objects.append(labels == HOLD_LABELS["object"])
        for side, masks in per_hand.items():
            masks.append(labels == HOLD_LABELS[side])
    return np.stack(objects), {side: np.stack(masks) for side, masks in per_hand.items()}


def read_label_masks(
    folder: str | Path, *, hand_side: str = "right", size: tuple[int, int] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(object, hand) boolean masks (N, H, W) from a folder of HOLD label images."""
    obj, hands = read_label_hand_masks(folder, hands=(hand_side,), size=size)
    return obj, hands[hand_side]
