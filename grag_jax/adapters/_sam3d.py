"""SAM 3D Objects: the Gaussian asset and its layout pose, from PyTorch3D camera axes to OpenCV.

SAM 3D Objects returns, per image, a Gaussian splat (saved as a 3DGS PLY, object-local
coordinates) and a layout ``rotation`` (quaternion w, x, y, z), ``translation`` (3) and
``scale`` (3, equal entries after its refinement). Its demo composes them as a PyTorch3D
``Transform3d().scale(s).rotate(R).translate(t)`` with ``R = quaternion_to_matrix(q)``, which
acts on row vectors, so a local point x lands in the camera at

    X_p3d = (s * x) @ R + t        (column vectors: X_p3d = R^T (s x) + t).

The camera is PyTorch3D's: x left, y up, z forward. OpenCV's is x right, y down, z forward,
so ``X_cv = F X_p3d`` with ``F = diag(-1, -1, 1)``. Hence the object-to-camera pose in OpenCV
axes is

    R_oc = F R^T,  t_oc = F t,  scale s (the mean of the three scale entries),

and with the frame's world-to-camera extrinsics ``(R_wc, t_wc)`` the object-to-world pose of
the sequence format is ``R_o = R_wc^T R_oc``, ``t_o = R_wc^T (t_oc - t_wc)``.

Poses file (this importer's input; SAM 3D has no file format for its pose): an ``.npz`` or
``.json`` with ``rotation`` (T, 4) wxyz, ``translation`` (T, 3), ``scale`` (T, 3), (T, 1) or
(T,), one row per frame (or a single row, the pose of frame ``frame`` only; the object is
then held static in the world). Optional ``frame_indices`` (T,) say which sequence frames the
rows belong to; frames without a row take the pose of the nearest frame that has one.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from ._frames import AdapterError

__all__ = [
    "PYTORCH3D_TO_OPENCV",
    "Sam3dPoses",
    "object_pose_to_world",
    "pytorch3d_layout_to_opencv",
    "read_sam3d_poses",
    "sam3d_world_trajectory",
]

#: ``X_cv = PYTORCH3D_TO_OPENCV @ X_p3d``: flip x (left -> right) and y (up -> down).
PYTORCH3D_TO_OPENCV = np.diag([-1.0, -1.0, 1.0])


@dataclasses.dataclass(frozen=True)
class Sam3dPoses:
    """Layout poses as stored (PyTorch3D conventions)."""

    rotation: np.ndarray
    """(M, 4) quaternions w, x, y, z (normalised on read)."""
    translation: np.ndarray
    """(M, 3)."""
    scale: np.ndarray
    """(M, 3)."""
    frame_indices: np.ndarray | None
    """(M,) sequence frame of each row, when given."""


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """PyTorch3D's ``quaternion_to_matrix`` (real part first), column-vector convention."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def read_sam3d_poses(path: str | Path) -> Sam3dPoses:
    """Read a poses file (``.npz`` or ``.json``; see module docs)."""
    path = Path(path)
    try:
        if path.suffix.lower() == ".json":
            raw = json.loads(path.read_text())
            if not isinstance(raw, dict):
                raise AdapterError(f"{path}: expected a JSON object")
        else:
            with np.load(path, allow_pickle=False) as data:
                raw = {k: data[k] for k in data.files}
    except FileNotFoundError as err:
        raise AdapterError(f"{path}: file not found") from err
    except (ValueError, OSError) as err:
        raise AdapterError(f"{path}: not readable ({err})") from err
    for key in ("rotation", "translation", "scale"):
        if key not in raw:
            raise AdapterError(f"{path}: missing field '{key}' (have {sorted(raw)})")
    rot = np.asarray(raw["rotation"], np.float64).reshape(-1, 4)
    m = rot.shape[0]
    trans = np.asarray(raw["translation"], np.float64)
    if trans.size != 3 * m:
        raise AdapterError(f"{path}: field 'translation' must be ({m}, 3), got {trans.shape}")
    trans = trans.reshape(m, 3)
    scale = np.asarray(raw["scale"], np.float64)
    if scale.size == m:
        scale = np.repeat(scale.reshape(m, 1), 3, axis=1)
    elif scale.size == 3 * m:
        scale = scale.reshape(m, 3)
    else:
        raise AdapterError(f"{path}: field 'scale' must be ({m}, 3) or ({m},), got {scale.shape}")
    norms = np.linalg.norm(rot, axis=1)
    if not np.all(np.isfinite(rot)) or np.any(norms < 1e-8):
        raise AdapterError(f"{path}: field 'rotation' holds a zero or non-finite quaternion")
    if not np.all(scale > 0):
        raise AdapterError(f"{path}: field 'scale' must be positive")
    frames = raw.get("frame_indices")
    if frames is not None:
        frames = np.asarray(frames, np.int64).reshape(-1)
        if frames.shape != (m,):
            raise AdapterError(f"{path}: field 'frame_indices' must have {m} entries")
    return Sam3dPoses(rot / norms[:, None], trans, scale, frames)


def pytorch3d_layout_to_opencv(
    rotation: np.ndarray, translation: np.ndarray, scale: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(R_oc, t_oc, s)``: object-to-camera in OpenCV axes, ``X_cv = s R_oc x + t_oc``.

    ``s`` is the mean of the three scale entries (they agree after SAM 3D's refinement; the
    sequence format has one isotropic scale).
    """
    R = _quat_to_matrix(np.asarray(rotation, np.float64))
    R_oc = PYTORCH3D_TO_OPENCV @ np.swapaxes(R, -1, -2)
    t_oc = np.einsum("ij,...j->...i", PYTORCH3D_TO_OPENCV, np.asarray(translation, np.float64))
    s = np.asarray(scale, np.float64).mean(axis=-1)
    return R_oc, t_oc, s


def object_pose_to_world(
    R_oc: np.ndarray, t_oc: np.ndarray, R_wc: np.ndarray, t_wc: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Object-to-world ``(R_o, t_o)`` from object-to-camera and world-to-camera poses."""
    Rc_T = np.swapaxes(R_wc, -1, -2)
    return Rc_T @ R_oc, np.einsum("...ij,...j->...i", Rc_T, t_oc - t_wc)


def sam3d_world_trajectory(
    poses: Sam3dPoses, R_wc: np.ndarray, t_wc: np.ndarray, *, frame: int = 0
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Object-to-world rotation (N, 3, 3), translation (N, 3), one scale, and the pose frames.

    Rows are mapped to their frames (``frame_indices``, or 0..M-1 when M == N, or ``frame``
    for a single row); frames without a row copy the world pose of the nearest posed frame.
    The scale is the median over rows.
    """
    n = R_wc.shape[0]
    m = poses.rotation.shape[0]
    if poses.frame_indices is not None:
        rows_at = poses.frame_indices
    elif m == n:
        rows_at = np.arange(n)
    elif m == 1:
        rows_at = np.array([frame])
    else:
        raise AdapterError(
            f"SAM 3D poses: {m} rows for {n} frames; give one row per frame, a single row, "
            "or 'frame_indices'"
        )
    if rows_at.min() < 0 or rows_at.max() >= n:
        raise AdapterError(f"SAM 3D poses: frame_indices outside 0..{n - 1}")
    R_oc, t_oc, s = pytorch3d_layout_to_opencv(poses.rotation, poses.translation, poses.scale)
    R_o, t_o = object_pose_to_world(R_oc, t_oc, R_wc[rows_at], t_wc[rows_at])
    nearest = np.abs(np.arange(n)[:, None] - rows_at[None, :]).argmin(axis=1)
    return R_o[nearest], t_o[nearest], float(np.median(s)), rows_at
