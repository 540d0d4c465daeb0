"""The on-disk sequence format, version 1: file names, field names, shapes and units.

See ``docs/FORMAT.md`` for the prose description. Everything a reader, writer and validator
agrees on is named here once.
"""

from __future__ import annotations

import dataclasses

import numpy as np

FORMAT_NAME = "grag-jax-sequence"
FORMAT_VERSION = 1
NUM_JOINTS = 21
NUM_ARTICULATION = 45
NUM_BETAS = 10

META_FILE = "meta.json"
RGB_DIR = "rgb"
OBJECT_MASK_DIR = "masks/object"
HAND_MASK_DIR = "masks/hand"
LABEL_DIR = "labels"
CAMERAS_FILE = "cameras.npz"
DEPTH_FILE = "depth.npy"
POINTMAP_FILE = "pointmap.npy"
JOINTS2D_FILE = "joints2d.npz"
CONTACT_FILE = "contact.json"
INIT_FILE = "init.npz"
GAUSSIANS_FILE = "object/gaussians.ply"
GT_FILE = "gt/gt.npz"
GT_HAND_VERTICES_FILE = "gt/hand_vertices.npy"

#: HOLD's label-image values (background 0, object 50, right hand 150, left hand 250).
HOLD_LABELS = {"background": 0, "object": 50, "right": 150, "left": 250}


def frame_name(index: int, suffix: str = ".png") -> str:
    """File name of frame ``index`` inside a per-frame folder: six digits, zero padded."""
    return f"{index:06d}{suffix}"


@dataclasses.dataclass(frozen=True)
class SequenceMeta:
    """``meta.json``: what a sequence is, before any array is read."""

    num_frames: int
    """N, the number of frames."""
    fps: float
    """Frame rate of the stored frames (after resampling), frames per second."""
    width: int
    """Image width W in pixels."""
    height: int
    """Image height H in pixels."""
    hand_side: str = "right"
    """Which hand is tracked: "right" or "left"."""
    depth_kind: str = "depth"
    """"depth" (depth.npy, z-depth in metres) or "pointmap" (pointmap.npy, camera-frame XYZ)."""
    mask_kind: str = "binary"
    """"binary" (masks/object and masks/hand) or "labels" (labels/, HOLD's values)."""
    rgb_suffix: str = ".png"
    """File suffix of the RGB frames (".png" or ".jpg")."""
    hand_model: str = "procedural"
    """Hand model the hand parameters refer to: "procedural" or a MANO/glTF file name."""
    object_mesh: str | None = None
    """Optional object mesh inside the sequence (e.g. "object/mesh.obj"), object-local, metres."""
    gt_object_mesh: str | None = None
    """Optional ground-truth object mesh (object-local, true size), for evaluation."""
    source: dict = dataclasses.field(default_factory=dict)
    """Free-form provenance (importer, upstream files, original frame indices...)."""

    def to_json(self) -> dict:
        data = dataclasses.asdict(self)
        return {"format": FORMAT_NAME, "version": FORMAT_VERSION, **data}


@dataclasses.dataclass(frozen=True)
class FrameBatch:
    """Per-frame data of ``T`` consecutive frames, as numpy arrays (host side)."""

    indices: np.ndarray
    """(T,) int, the frame indices."""
    rgb: np.ndarray
    """(T, H, W, 3) uint8 RGB."""
    object_mask: np.ndarray
    """(T, H, W) bool, object pixels."""
    hand_mask: np.ndarray
    """(T, H, W) bool, hand pixels (the tracked hand)."""
    depth: np.ndarray
    """(T, H, W) float32 z-depth in metres along the camera axis; 0 where unknown."""
    K: np.ndarray
    """(T, 3, 3) intrinsics in pixels."""
    R_wc: np.ndarray
    """(T, 3, 3) world-to-camera rotation."""
    t_wc: np.ndarray
    """(T, 3) world-to-camera translation, metres."""
    joints2d: np.ndarray
    """(T, 21, 2) detected 2D hand joints, pixels (u, v)."""
    joints2d_conf: np.ndarray
    """(T, 21) detection confidence in [0, 1]; 0 means missing."""
    contact: np.ndarray
    """(T,) float32 contact flag c_t in {0, 1}."""


@dataclasses.dataclass(frozen=True)
class HandObjectState:
    """Per-frame hand and object parameters: the Stage 1–2 initialisation, or ground truth.

    Object: ``X_world = object_scale * object_R[t] @ x + object_t[t]`` for an object-local point
    x of the Gaussian asset. Hand: MANO-style parameters in the world frame, articulation in
    the flat-hand convention (no hands_mean added), world vertices
    ``hand_scale * MANO(betas, pose, global_orient) + hand_transl``.
    """

    object_R: np.ndarray
    """(N, 3, 3) object-to-world rotation."""
    object_t: np.ndarray
    """(N, 3) object-to-world translation, metres."""
    object_scale: float
    """One object scale for the whole sequence."""
    hand_pose: np.ndarray
    """(N, 45) articulation, axis-angle per joint (15 joints), flat-hand convention."""
    hand_global_orient: np.ndarray
    """(N, 3) global orientation, axis-angle, world frame."""
    hand_transl: np.ndarray
    """(N, 3) translation, metres, world frame."""
    hand_betas: np.ndarray
    """(10,) shape coefficients."""
    hand_scale: float
    """One hand scale for the whole sequence."""
    joints3d: np.ndarray | None = None
    """(N, 21, 3) world-frame 3D joints (ground truth only), metres."""
    contact: np.ndarray | None = None
    """(N,) true contact flags (ground truth only)."""

    #: NPZ keys and their per-frame shapes (None: a scalar or a per-sequence array).
    PER_FRAME = {
        "object_R": (3, 3),
        "object_t": (3,),
        "hand_pose": (NUM_ARTICULATION,),
        "hand_global_orient": (3,),
        "hand_transl": (3,),
    }

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {
            "object_R": np.asarray(self.object_R, np.float64),
            "object_t": np.asarray(self.object_t, np.float64),
            "object_scale": np.asarray(self.object_scale, np.float64),
            "hand_pose": np.asarray(self.hand_pose, np.float64),
            "hand_global_orient": np.asarray(self.hand_global_orient, np.float64),
            "hand_transl": np.asarray(self.hand_transl, np.float64),
            "hand_betas": np.asarray(self.hand_betas, np.float64),
            "hand_scale": np.asarray(self.hand_scale, np.float64),
        }
        if self.joints3d is not None:
            out["joints3d"] = np.asarray(self.joints3d, np.float64)
        if self.contact is not None:
            out["contact"] = np.asarray(self.contact, np.float32)
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> HandObjectState:
        return cls(
            object_R=arrays["object_R"],
            object_t=arrays["object_t"],
            object_scale=float(arrays["object_scale"]),
            hand_pose=arrays["hand_pose"],
            hand_global_orient=arrays["hand_global_orient"],
            hand_transl=arrays["hand_transl"],
            hand_betas=arrays["hand_betas"],
            hand_scale=float(arrays["hand_scale"]),
            joints3d=arrays.get("joints3d"),
            contact=arrays.get("contact"),
        )

    def slice(self, start: int, stop: int) -> HandObjectState:
        """The frames ``start:stop`` (shared scalars and betas kept)."""
        return dataclasses.replace(
            self,
            object_R=self.object_R[start:stop],
            object_t=self.object_t[start:stop],
            hand_pose=self.hand_pose[start:stop],
            hand_global_orient=self.hand_global_orient[start:stop],
            hand_transl=self.hand_transl[start:stop],
            joints3d=None if self.joints3d is None else self.joints3d[start:stop],
            contact=None if self.contact is None else self.contact[start:stop],
        )


# Aliases that say what a state is for.
Initialisation = HandObjectState
GroundTruth = HandObjectState
