"""The hand-preview command renders the three preset poses to PNG."""

from __future__ import annotations

import cv2
import numpy as np

from grag_jax.cli import main
from grag_jax.hand import default_hand, hand_forward, preset_pose


def test_hand_preview_command_writes_pngs(tmp_path):
    assert main(["hand-preview", "--out", str(tmp_path), "--size", "96"]) == 0
    for name in ("open", "fist", "pinch"):
        image = cv2.imread(str(tmp_path / f"hand_{name}.png"))
        assert image is not None and image.shape == (96, 3 * 96, 3)
        drawn = (image < 250).any(axis=2).mean()
        assert 0.05 < drawn < 0.6, name
    assert (tmp_path / "hand_preview.png").is_file()


def test_preset_poses_do_what_they_say():
    hand = default_hand()
    zeros = np.zeros(3)
    tips = {}
    for name in ("open", "fist", "pinch"):
        out = hand_forward(hand, np.zeros(10), preset_pose(hand, name), zeros, zeros)
        tips[name] = np.asarray(out.joints)
    palm = tips["open"][[0, 5, 9, 13, 17]].mean(0)
    # Fist: fingertips curl back close to the palm; pinch: thumb and index tips touch.
    for k in (8, 12, 16, 20):
        assert np.linalg.norm(tips["fist"][k] - palm) < 0.6 * np.linalg.norm(tips["open"][k] - palm)
    assert np.linalg.norm(tips["pinch"][4] - tips["pinch"][8]) < 0.003
