"""The on-disk sequence format, version 1: file names, field names, shapes and units.

See ``docs/FORMAT.md`` for the prose description. Everything a reader, writer and validator
agrees on is named here once.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

#: The ``format`` value of every sequence's meta.json.
FORMAT_NAME = "grag-jax-sequence"
#: The version of the format this package reads and writes (docs/FORMAT.md).
FORMAT_VERSION = 1
#: 2D and 3D hand joints per frame (the OpenPose / MANO 21-joint order).
NUM_JOINTS = 21
NUM_ARTICULATION = 45
NUM_BETAS = 10

#: Sequence metadata: format, version, fps, image size, hand model, provenance.
META_FILE = "meta.json"
#: Per-frame RGB images (``000000.png`` ...).
RGB_DIR = "rgb"
#: Per-frame binary object masks (Stage 1).
OBJECT_MASK_DIR = "masks/object"
#: Per-frame binary hand masks (Stage 1) of a single-hand folder; a two-hand folder has one
#: folder per hand instead (`hand_mask_dir`).
HAND_MASK_DIR = "masks/hand"
#: Per-frame HOLD label images, an alternative to the two mask folders.
LABEL_DIR = "labels"
#: Per-frame intrinsics K and world-to-camera pose.
CAMERAS_FILE = "cameras.npz"
#: Per-frame metric depth maps, (T, H, W) metres.
DEPTH_FILE = "depth.npy"
#: Per-frame pointmaps, (T, H, W, 3) camera-frame metres (an alternative to the depth maps).
POINTMAP_FILE = "pointmap.npy"
#: Per-frame 2D hand joints and their confidences.
JOINTS2D_FILE = "joints2d.npz"
#: Per-frame hand-object contact flags (a list of 0/1 or VLM intervals).
CONTACT_FILE = "contact.json"
#: The Stage 1-2 initialisation (a `HandObjectState`).
INIT_FILE = "init.npz"
#: The object's 3D Gaussian asset (3DGS PLY).
GAUSSIANS_FILE = "object/gaussians.ply"
#: Ground truth, when the sequence has it (a `HandObjectState` with joints3d and contact).
GT_FILE = "gt/gt.npz"
#: Ground-truth hand vertices, (T, V, 3) world metres, when the hand model has them (a
#: single-hand folder; a two-hand folder has one file per hand, `gt_hand_vertices_file`).
GT_HAND_VERTICES_FILE = "gt/hand_vertices.npy"
#: The tracker's result, in a tracker output folder (docs/OUTPUT.md), not a sequence folder.
RESULT_FILE = "result.npz"

#: HOLD's label-image values (background 0, object 50, right hand 150, left hand 250).
HOLD_LABELS = {"background": 0, "object": 50, "right": 150, "left": 250}

#: The hand sides, in the order a two-hand folder lists them (``meta.json: hands``).
HAND_SIDES = ("left", "right")
#: Array keys that belong to one hand: a two-hand folder stores each as ``<side>_<key>``
#: (`hand_key`) in ``joints2d.npz``, ``init.npz`` and ``gt/gt.npz``; the object's keys
#: (``object_R``, ``object_t``, ``object_scale``, ``object_points``) are shared, unprefixed.
PER_HAND_KEYS = (
    "uv",
    "conf",
    "hand_pose",
    "hand_global_orient",
    "hand_transl",
    "hand_betas",
    "hand_scale",
    "joints3d",
    "contact",
    "hand_vertices",
)
#: The field of ``contact.json`` in a two-hand folder: ``{"hands": {"left": ..., "right": ...}}``.
CONTACT_HANDS_FIELD = "hands"


def frame_name(index: int, suffix: str = ".png") -> str:
    """File name of frame ``index`` inside a per-frame folder: six digits, zero padded."""
    return f"{index:06d}{suffix}"


def hand_mask_dir(side: str) -> str:
    """The binary mask folder of hand ``side`` in a two-hand folder (``masks/hand_left``)."""
    return f"{HAND_MASK_DIR}_{side}"


def gt_hand_vertices_file(side: str) -> str:
    """The ground-truth vertex file of hand ``side`` in a two-hand folder."""
    stem, suffix = GT_HAND_VERTICES_FILE.rsplit(".", 1)
    return f"{stem}_{side}.{suffix}"


def hand_key(key: str, side: str | None) -> str:
    """The stored name of array ``key``: ``<side>_<key>`` for a hand's key in a two-hand
    folder (``side`` given), else ``key`` (the object's keys, and every single-hand key)."""
    return f"{side}_{key}" if side is not None and key in PER_HAND_KEYS else key


def prefix_hand_keys(arrays: Mapping[str, np.ndarray], side: str | None) -> dict:
    """``arrays`` with each hand key renamed as stored for hand ``side`` (see `hand_key`)."""
    return {hand_key(key, side): value for key, value in arrays.items()}


def select_hand_keys(arrays: Mapping[str, np.ndarray], side: str | None) -> dict:
    """The arrays of hand ``side`` under their plain names, with the shared object arrays:
    the inverse of `prefix_hand_keys` (the other hand's arrays are left out)."""
    if side is None:
        return dict(arrays)
    plain = {hand_key(key, side): key for key in PER_HAND_KEYS}
    return {
        plain.get(name, name): value
        for name, value in arrays.items()
        if name in plain or name not in _ANY_HAND_KEY
    }


#: Every name a hand's array can have, plain or prefixed with either side.
_ANY_HAND_KEY = frozenset(PER_HAND_KEYS) | {
    hand_key(key, side) for side in HAND_SIDES for key in PER_HAND_KEYS
}


def hands_problem(hands, hand_side: str) -> str | None:
    """What is wrong with a ``meta.json: hands`` value, or None when it is valid.

    Valid: ``["right"]``, ``["left"]`` (equal to ``hand_side``) or both sides in any order.
    Every fault is named in one message (values, duplicates, agreement with ``hand_side``).
    """
    expected = "expected ['right'], ['left'] or ['left', 'right']"
    if not isinstance(hands, list | tuple) or not all(isinstance(h, str) for h in hands):
        return f"must be a list of hand sides ({expected}), got {hands!r}"
    faults = []
    unknown = sorted({h for h in hands if h not in HAND_SIDES})
    if unknown:
        faults.append(f"unknown side(s) {unknown}")
    repeated = sorted({h for h in hands if hands.count(h) > 1})
    if repeated:
        faults.append(f"{repeated} listed more than once")
    if not hands:
        faults.append("no hand listed")
    elif len(set(hands)) == 1 and not unknown and hands[0] != hand_side:
        faults.append(
            f"one hand {hands[0]!r} but hand_side is {hand_side!r} (with one hand they agree)"
        )
    return f"{'; '.join(faults)} ({expected})" if faults else None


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
    hands: tuple[str, ...] | None = None
    """The hands the folder holds data for, sorted (``("left", "right")`` for two); None, as
    in every folder written before two-hand support, means ``(hand_side,)``. With two hands,
    ``hand_side`` names the one a single-hand consumer (tracking, evaluation, the viewer)
    uses."""

    def __post_init__(self):
        if self.hands is not None:
            problem = hands_problem(self.hands, self.hand_side)
            if problem is not None:
                raise ValueError(f"SequenceMeta: field 'hands' {problem}")
            object.__setattr__(self, "hands", tuple(sorted(self.hands)))

    @property
    def tracked_hands(self) -> tuple[str, ...]:
        """The sides this folder holds hand data for: ``hands``, or ``(hand_side,)``."""
        return self.hands if self.hands is not None else (self.hand_side,)

    @property
    def two_hands(self) -> bool:
        """Whether the folder stores both hands (per-hand folders, prefixed keys)."""
        return len(self.tracked_hands) == 2

    def hand_prefix(self, side: str) -> str | None:
        """The key prefix of hand ``side`` (`hand_key`): the side with two hands, else None."""
        return side if self.two_hands else None

    def hand_mask_folder(self, side: str) -> str:
        """Where the binary masks of hand ``side`` are (``mask_kind: binary``)."""
        return hand_mask_dir(side) if self.two_hands else HAND_MASK_DIR

    def hand_vertices_file(self, side: str) -> str:
        """Where the ground-truth vertices of hand ``side`` are, when stored."""
        return gt_hand_vertices_file(side) if self.two_hands else GT_HAND_VERTICES_FILE

    def to_json(self) -> dict:
        """``meta.json``'s content; ``hands`` only when given (next to ``hand_side``)."""
        data = dataclasses.asdict(self)
        hands = data.pop("hands")
        out = {"format": FORMAT_NAME, "version": FORMAT_VERSION}
        for key, value in data.items():
            out[key] = value
            if key == "hand_side" and hands is not None:
                out["hands"] = list(hands)
        return out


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
    other_hand_mask: np.ndarray | None = None
    """(T, H, W) bool, pixels of the hand that is not tracked, in a two-hand folder (None in a
    single-hand one): the other hand can hide the object too."""


@dataclasses.dataclass(frozen=True)
class HandObjectState:
    """Per-frame hand and object parameters: the Stage 1–2 initialisation, ground truth, or a
    tracking result (``result.npz``: the tracker's output and the evaluation's input).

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
    object_points: np.ndarray | None = None
    """(P, 3) predicted object shape, object-local (results only; default: the asset means)."""
    hand_vertices: np.ndarray | None = None
    """(N, V, 3) world-frame hand vertices (results only; default: posed from the parameters)."""

    #: NPZ keys and their per-frame shapes (None: a scalar or a per-sequence array).
    PER_FRAME = {
        "object_R": (3, 3),
        "object_t": (3,),
        "hand_pose": (NUM_ARTICULATION,),
        "hand_global_orient": (3,),
        "hand_transl": (3,),
    }

    @property
    def num_frames(self) -> int:
        """N, the number of frames."""
        return int(np.shape(self.object_R)[0])

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The NPZ arrays (float64; contact float32); optional fields only when present."""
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
        for key in ("object_points", "hand_vertices"):
            if getattr(self, key) is not None:
                out[key] = np.asarray(getattr(self, key), np.float64)
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> HandObjectState:
        """From NPZ arrays as `to_arrays` writes them (keys of other fields are ignored)."""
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
            object_points=arrays.get("object_points"),
            hand_vertices=arrays.get("hand_vertices"),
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
            hand_vertices=None if self.hand_vertices is None else self.hand_vertices[start:stop],
        )


# Aliases that say what a state is for.
Initialisation = HandObjectState
GroundTruth = HandObjectState
