"""A sequence's copy in which no input shows the hand in some frames.

A hand that enters or leaves the picture, or that something hides entirely, leaves frames
where neither its mask nor a 2D joint detector sees it. `hide_hand` makes such frames from any
single-hand sequence folder: the hand's mask emptied and its 2D joints' confidences set to 0
in the frames given, everything else as it was (the stress test of
``benchmarks/hide_hand.py``; docs/OBJECTIVE.md, "A hand the images do not show").
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

__all__ = ["hide_hand"]


def hide_hand(seq: str | Path, out: str | Path, frames: Sequence[int]) -> Path:
    """Copy ``seq`` to ``out`` (replacing it) without the hand's mask and 2D joints in
    ``frames``; lists them in ``out/hidden_hand.json``. Single-hand folders only (a two-hand
    folder's per-hand arrays are refused with a ValueError)."""
    seq, out = Path(seq), Path(out)
    joints = dict(np.load(seq / "joints2d.npz"))
    if "conf" not in joints:
        raise ValueError(f"{seq / 'joints2d.npz'}: hide_hand needs a single-hand 'conf' array")
    frames = sorted({int(t) for t in frames})
    if out.exists():
        shutil.rmtree(out)
    shutil.copytree(seq, out)
    for t in frames:
        path = out / "masks" / "hand" / f"{t:06d}.png"
        mask = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(path), np.zeros_like(mask))
    joints["conf"][frames] = 0.0
    np.savez(out / "joints2d.npz", **joints)
    (out / "hidden_hand.json").write_text(json.dumps({"frames": frames}))
    return out
