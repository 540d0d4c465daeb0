"""A HOLD ``build/`` folder: images, label masks, cameras, MANO and object poses.

Layout (written by HOLD's ``generator/scripts/build_dataset.py``):

* ``image/0000.png ...``: RGB frames; ``mask/0000.png ...``: greyscale labels (background 0,
  object 50, right hand 150, left hand 250); ``corres.txt`` (optional): original file names.
* ``data.npy``: a pickled dict, read with ``np.load(path, allow_pickle=True).item()`` (only do
  this with files you trust: unpickling runs code). Keys read:

  - ``cameras``: ``world_mat_i`` (4x4) and ``scale_mat_i`` (4x4) per frame, as in IDR/NeuS.
    ``world_mat_i = [K 0; 0 1] [R | t]`` projects HOLD's world (the un-normalised one in which
    the MANO and object parameters live, metres) to pixels; ``scale_mat_i`` only maps HOLD's
    unit-sphere normalised coordinates to that world (``P = world_mat @ scale_mat`` acts on
    normalised points), so it is not needed here. K, R, t come from an RQ decomposition of
    ``world_mat_i[:3, :4]``; R is OpenCV-style world-to-camera (HOLD's world is OpenGL-like,
    camera looking down -z, so R is usually diag(1, -1, -1)).
  - ``entities[side]`` for ``side`` in right/left (a bimanual build has both, and its label
    images both hand labels): ``hand_poses`` (N, 48) = global orientation (3, axis-angle)
    then articulation (45), ``hand_trans`` (N, 3), ``mean_shape`` (10,).
    HOLD's MANO layer uses ``flat_hand_mean=False``: its articulation is relative to MANO's
    ``hands_mean``, so the flat-hand articulation stored here is ``pose + hands_mean`` (of the
    hand model given; the procedural default model has hands_mean = 0, so pass the real MANO
    model when importing HOLD data).
  - ``entities["object"]``: ``object_poses`` (N, 6) = axis-angle (3) then translation (3),
    ``obj_scale`` (float), ``pts.cano`` (P, 3) canonical object points (HOLD's normalised
    COLMAP frame) and ``norm_mat`` (4x4). HOLD places the object as
    ``X = R (obj_scale * x) + t`` with ``x = (norm_mat^-1 [p; 1])[:3]`` the de-normalised
    canonical point, which is exactly this format's ``X = s R x + t``.

HOLD has no depth: depth is stored as 0 (unknown) unless given another way. It has no Gaussian
asset either: one is built from ``pts.cano`` (see `gaussians_from_points`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ._frames import AdapterError, list_images
from ._rigid import decompose_projection, rotation_matrix

__all__ = ["HoldBuild", "HoldHand", "read_hold_build"]


@dataclasses.dataclass(frozen=True)
class HoldHand:
    """One hand of a HOLD build folder (``entities.<side>``), as HOLD stores it:
    ``global_orient`` (N, 3) axis-angle, ``pose_relative`` (N, 45) articulation relative to
    MANO's hands_mean, ``transl`` (N, 3), ``betas`` (10,)."""

    global_orient: np.ndarray
    pose_relative: np.ndarray
    transl: np.ndarray
    betas: np.ndarray


@dataclasses.dataclass(frozen=True)
class HoldBuild:
    """What is read from a HOLD build folder: the object, the cameras and the hands read.

    ``hands`` holds every hand read (``{side: HoldHand}``); `hand` is the one of ``side``.
    """

    image_paths: list[Path]
    mask_paths: list[Path]
    K: np.ndarray
    """(N, 3, 3)."""
    R_wc: np.ndarray
    """(N, 3, 3)."""
    t_wc: np.ndarray
    """(N, 3)."""
    hands: dict[str, HoldHand]
    object_R: np.ndarray
    """(N, 3, 3) object-to-world."""
    object_t: np.ndarray
    """(N, 3)."""
    object_scale: float
    object_points: np.ndarray
    """(P, 3) object-local points (de-normalised ``pts.cano``)."""
    side: str

    @property
    def hand(self) -> HoldHand:
        """The hand ``side`` (the one a single-hand import uses)."""
        return self.hands[self.side]


def _get(d, key, where: str, path: Path):
    if not isinstance(d, dict) or key not in d:
        have = sorted(d) if isinstance(d, dict) else type(d).__name__
        raise AdapterError(f"{path}: missing field '{where}{key}' (have {have})")
    return d[key]


def _read_hand(entities: dict, side: str, n: int, path: Path) -> HoldHand:
    """``entities.<side>`` of ``data.npy``, checked against the ``n`` frames."""
    hand = _get(entities, side, "entities.", path)
    poses = np.asarray(_get(hand, "hand_poses", f"entities.{side}.", path), np.float64)
    trans = np.asarray(_get(hand, "hand_trans", f"entities.{side}.", path), np.float64)
    betas = np.asarray(_get(hand, "mean_shape", f"entities.{side}.", path), np.float64)
    if poses.shape != (n, 48) or trans.shape != (n, 3):
        raise AdapterError(
            f"{path}: entities.{side}.hand_poses must be ({n}, 48) and hand_trans ({n}, 3), "
            f"got {poses.shape} and {trans.shape}"
        )
    betas = betas.reshape(-1)
    if betas.shape != (10,):
        raise AdapterError(f"{path}: entities.{side}.mean_shape must have 10 values")
    return HoldHand(
        global_orient=poses[:, :3].copy(),
        pose_relative=poses[:, 3:].copy(),
        transl=trans,
        betas=betas,
    )


def read_hold_build(
    build: str | Path, *, hand_side: str = "right", hands: Sequence[str] | None = None
) -> HoldBuild:
    """Read a HOLD ``build/`` folder (see module docs): the hands ``hands`` (default: only
    ``hand_side``; ``("left", "right")`` for a bimanual build), ``hand_side`` among them."""
    build = Path(build)
    path = build / "data.npy"
    if not path.is_file():
        raise AdapterError(f"{path}: file not found (expected a HOLD build folder)")
    try:
        data = np.load(path, allow_pickle=True).item()
    except (ValueError, OSError, AttributeError) as err:
        raise AdapterError(f"{path}: not a pickled dict saved with np.save ({err})") from err
    images = list_images(build / "image")
    masks = list_images(build / "mask") if (build / "mask").is_dir() else []
    n = len(images)
    if masks and len(masks) != n:
        raise AdapterError(f"{build}: {len(images)} images but {len(masks)} masks")
    cameras = _get(data, "cameras", "", path)
    Ks, Rs, ts = [], [], []
    for i in range(n):
        P = np.asarray(_get(cameras, f"world_mat_{i}", "cameras.", path), np.float64)
        if P.shape not in ((3, 4), (4, 4)):
            raise AdapterError(f"{path}: cameras.world_mat_{i} must be 4x4 or 3x4, got {P.shape}")
        K, R, t = decompose_projection(P)
        Ks.append(K)
        Rs.append(R)
        ts.append(t)
    entities = _get(data, "entities", "", path)
    sides = (hand_side,) if hands is None else tuple(hands)
    if hand_side not in sides:
        raise AdapterError(f"hand_side {hand_side!r} must be one of the hands read {list(sides)}")
    read = {side: _read_hand(entities, side, n, path) for side in sides}
    obj = _get(entities, "object", "entities.", path)
    obj_poses = np.asarray(_get(obj, "object_poses", "entities.object.", path), np.float64)
    if obj_poses.shape != (n, 6):
        raise AdapterError(
            f"{path}: entities.object.object_poses must be ({n}, 6), got {obj_poses.shape}"
        )
    scale = float(_get(obj, "obj_scale", "entities.object.", path))
    cano = np.asarray(_get(obj, "pts.cano", "entities.object.", path), np.float64).reshape(-1, 3)
    norm_mat = np.asarray(obj.get("norm_mat", np.eye(4)), np.float64)
    homog = np.concatenate([cano, np.ones((cano.shape[0], 1))], axis=1)
    local = (np.linalg.inv(norm_mat) @ homog.T).T
    local = local[:, :3] / local[:, 3:4]
    return HoldBuild(
        image_paths=images,
        mask_paths=masks,
        K=np.stack(Ks),
        R_wc=np.stack(Rs),
        t_wc=np.stack(ts),
        hands=read,
        object_R=rotation_matrix(obj_poses[:, :3]),
        object_t=obj_poses[:, 3:].copy(),
        object_scale=scale,
        object_points=local,
        side=hand_side,
    )
