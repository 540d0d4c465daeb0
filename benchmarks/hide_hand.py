"""Copies of suite sequences in which the images do not show the hand in some frames.

    python benchmarks/hide_hand.py --suite DIR --out DIR_HIDDEN [--only NAME ...]
        [--min-distance 0.03]

A hand that enters or leaves the picture, or that something hides entirely, leaves frames in
which no input shows it: no pixel of its mask, no detected 2D joint. This writes a copy of
each sequence of ``--suite`` with the hand's mask emptied and its 2D joints' confidences set
to 0 in every frame where the true hand is more than ``--min-distance`` metres from the
object and its mask does not touch the object's (so nothing else in the frame changes: the
object's mask and the images are those of the original, and no hidden hand pixel was an
occluder of the object). The hidden frames are listed in ``DIR_HIDDEN/<name>/hidden_hand.json``.
Then, for instance, ``python benchmarks/ablation.py --suite DIR_HIDDEN --out RUNS --mode
sequential --configs full no_hold_unseen`` measures what the tracker does with such frames
(README, "Tracking"; docs/OBJECTIVE.md, "A hand the images do not show").
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from _suite_copies import copy_parser, suite_entries  # noqa: E402

from grag_jax.synth import hide_hand  # noqa: E402


def hidden_frames(seq: Path, min_distance: float) -> list[int]:
    """Frames whose true hand is farther than ``min_distance`` from the object and whose hand
    mask, grown by 2 pixels, does not touch the object mask."""
    meta = json.loads((seq / "meta.json").read_text())
    distance = meta["source"]["gt_min_hand_object_distance_m"]
    kernel = np.ones((5, 5), np.uint8)
    frames = []
    for t, d in enumerate(distance):
        if d <= min_distance:
            continue
        hand = cv2.imread(str(seq / "masks" / "hand" / f"{t:06d}.png"), cv2.IMREAD_UNCHANGED)
        obj = cv2.imread(str(seq / "masks" / "object" / f"{t:06d}.png"), cv2.IMREAD_UNCHANGED)
        if not np.any(cv2.dilate((hand > 0).astype(np.uint8), kernel) & (obj > 0)):
            frames.append(t)
    return frames


def main(argv=None) -> int:
    parser = copy_parser(__doc__.splitlines()[0])
    parser.add_argument("--min-distance", type=float, default=0.03, help="metres")
    args = parser.parse_args(argv)
    suite, out = Path(args.suite), Path(args.out)
    names = suite_entries(suite, args.only)
    if names is None:
        return 2
    for name in names:
        frames = hidden_frames(suite / name, args.min_distance)
        hide_hand(suite / name, out / name, frames)  # grag_jax.synth.hide_hand
        print(f"{name}: hand hidden in frames {frames}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
