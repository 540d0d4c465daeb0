"""A sequence's copy with the Stage 1 errors the generator does not draw.

The generator's Stage 1-2 errors (docs/SYNTH.md) perturb what the tracker is told about the
hand, the object and the depth map, but its cameras are exact and its images show the asset's
own colours. Upstream models get those wrong too: a monocular camera estimator's focal
length is off by a few per cent and its poses jitter from frame to frame, and a generated
asset's colours are a white balance away from the video's. `perturb_inputs` copies any
sequence folder with such errors added, so the same scenes can be tracked with and without
them (`benchmarks/perturb_inputs.py` for a suite; README, "Inputs the suite does not have").
The ground truth is left as it was: the truth did not change, only what the tracker is told.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["InputErrors", "perturb_inputs"]


@dataclasses.dataclass(frozen=True)
class InputErrors:
    """Errors of the camera estimate and of the images' colours (all off: the identity)."""

    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Gains on the red, green and blue channels of every RGB frame (clipped to the 8-bit
    range): a colour cast the asset's colours do not share."""
    focal_factor: float = 1.0
    """Every frame's focal lengths (fx, fy) times this; the principal point is kept."""
    camera_rotation_deg: float = 0.0
    """Per-frame error of each world-to-camera rotation, degrees (std per axis, drawn
    independently every frame: a pose estimator's jitter)."""
    camera_translation_m: float = 0.0
    """Per-frame error of each world-to-camera translation, metres (std per axis)."""

    def __post_init__(self):
        gains = tuple(float(g) for g in self.white_balance)
        if len(gains) != 3 or not all(math.isfinite(g) and g > 0 for g in gains):
            raise ValueError(
                f"InputErrors.white_balance: expected three positive finite gains, got "
                f"{self.white_balance!r}"
            )
        object.__setattr__(self, "white_balance", gains)
        if not (math.isfinite(self.focal_factor) and self.focal_factor > 0):
            raise ValueError(
                f"InputErrors.focal_factor: expected a positive finite factor, got "
                f"{self.focal_factor!r}"
            )
        for name in ("camera_rotation_deg", "camera_translation_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"InputErrors.{name}: expected a finite value >= 0, got {value!r}")


def perturb_inputs(seq: str | Path, out: str | Path, errors: InputErrors, *, seed: int = 0) -> Path:
    """Copy ``seq`` to ``out`` (replacing it) with ``errors`` in its images and cameras.

    Writes ``out/input_errors.json``: the errors and, for the camera jitter, the realised
    per-frame rotation angles (degrees) and translation offsets (metres). Files the errors do
    not touch are copied unchanged; the RGB frames are rewritten only when the white balance
    is not the identity. ``seed`` draws the camera jitter.
    """
    seq, out = Path(seq), Path(out)
    cameras_path = seq / "cameras.npz"
    if not cameras_path.is_file():
        raise ValueError(f"{cameras_path}: missing (expected K, R_wc, t_wc)")
    cameras = dict(np.load(cameras_path))
    for key in ("K", "R_wc", "t_wc"):
        if key not in cameras:
            raise ValueError(f"{cameras_path}: field '{key}' missing (expected K, R_wc, t_wc)")
    if out.exists():
        shutil.rmtree(out)
    shutil.copytree(seq, out)

    gains = np.asarray(errors.white_balance)
    if np.any(gains != 1.0):
        for frame in sorted((out / "rgb").iterdir()):
            _apply_white_balance(frame, gains)

    intrinsics = np.array(cameras["K"], np.float64)
    intrinsics[..., 0, 0] *= errors.focal_factor
    intrinsics[..., 1, 1] *= errors.focal_factor
    cameras["K"] = intrinsics.astype(cameras["K"].dtype)

    rng = np.random.default_rng(seed)
    num_frames = cameras["R_wc"].shape[0]
    rotvecs = rng.normal(size=(num_frames, 3)) * np.radians(errors.camera_rotation_deg)
    offsets = rng.normal(size=(num_frames, 3)) * errors.camera_translation_m
    # The error is the camera's: a world point's camera coordinates R x + t are turned by
    # the rotation error and shifted by the translation error.
    turn = Rotation.from_rotvec(rotvecs).as_matrix()
    rotation = np.einsum("nij,njk->nik", turn, cameras["R_wc"])
    translation = np.einsum("nij,nj->ni", turn, cameras["t_wc"]) + offsets
    cameras["R_wc"] = rotation.astype(cameras["R_wc"].dtype)
    cameras["t_wc"] = translation.astype(cameras["t_wc"].dtype)
    np.savez(out / "cameras.npz", **cameras)

    record = dataclasses.asdict(errors) | {
        "seed": seed,
        "camera_rotation_error_deg": np.degrees(np.linalg.norm(rotvecs, axis=1)).tolist(),
        "camera_translation_error_m": offsets.tolist(),
    }
    (out / "input_errors.json").write_text(json.dumps(record, indent=1))
    return out


def _apply_white_balance(path: Path, gains: np.ndarray) -> None:
    """Rewrite one 8-bit RGB frame with per-channel ``gains`` (red, green, blue)."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 3 or image.shape[2] < 3:
        raise ValueError(f"{path}: expected an RGB image")
    scaled = image.astype(np.float64)
    # OpenCV holds the channels as blue, green, red.
    scaled[..., :3] *= gains[::-1]
    cv2.imwrite(str(path), np.clip(np.rint(scaled), 0, 255).astype(image.dtype))
