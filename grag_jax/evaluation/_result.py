"""Reading and writing what the tracker outputs (``result.npz``), and the initialisation seen
as such a result. A result is a `grag_jax.formats.HandObjectState` that carries ``joints3d``
(and optionally ``object_points`` and ``hand_vertices``): the type the tracker returns."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..formats import RESULT_FILE, HandObjectState

__all__ = [
    "load_result",
    "save_result",
    "result_from_initialisation",
    "RESULT_KEYS",
]

#: Required keys of result.npz and their per-frame shapes (None: one value per sequence).
RESULT_KEYS = {
    "object_R": (3, 3),
    "object_t": (3,),
    "object_scale": None,
    "hand_pose": (45,),
    "hand_global_orient": (3,),
    "hand_transl": (3,),
    "hand_betas": None,
    "hand_scale": None,
    "joints3d": (21, 3),
}


def load_result(path: str | Path) -> HandObjectState:
    """Read ``result.npz`` (or a folder holding one), checking every key, shape and value.

    Raises ``FileNotFoundError`` or ``ValueError`` (the message names the file and field),
    and ``OutputsIncompleteError`` (a ``ValueError``) for a tracker output folder whose
    publication was interrupted.
    """
    from ..formats import FormatError, read_npz, verify_outputs

    path = Path(path)
    if path.is_dir():
        path = path / RESULT_FILE
    if path.name == RESULT_FILE and path.parent.is_dir():
        # A tracker's output folder is published as one unit: refuse a half-published one.
        verify_outputs(path.parent)
    if not path.is_file():
        if not path.parent.is_dir() or not (path.exists() or path.suffix == ".npz"):
            raise FileNotFoundError(f"{path}: no such folder or file")
        raise FileNotFoundError(f"{path}: no tracking result here (expected {RESULT_FILE})")
    try:
        arrays = read_npz(path)
    except FormatError as err:
        raise ValueError(str(err)) from None
    missing = [k for k in RESULT_KEYS if k not in arrays]
    if missing:
        raise ValueError(f"{path}: missing keys {missing} (expected {list(RESULT_KEYS)})")
    n = arrays["object_R"].shape[0] if arrays["object_R"].ndim == 3 else -1
    for key, shape in RESULT_KEYS.items():
        got = arrays[key].shape
        if shape is None:
            want = (10,) if key == "hand_betas" else ()
            if got != want and not (key == "hand_betas" and got[-1:] == (10,)):
                raise ValueError(f"{path}: field '{key}' has shape {got}, expected {want}")
        elif got != (n,) + shape:
            raise ValueError(f"{path}: field '{key}' has shape {got}, expected {(n,) + shape}")
        if arrays[key].dtype.kind not in "fiu":
            raise ValueError(f"{path}: field '{key}' has dtype {arrays[key].dtype}, expected float")
        if not np.all(np.isfinite(arrays[key])):
            raise ValueError(f"{path}: field '{key}' has non-finite values")
    betas = arrays["hand_betas"]
    return HandObjectState(
        object_R=arrays["object_R"].astype(np.float64),
        object_t=arrays["object_t"].astype(np.float64),
        object_scale=float(arrays["object_scale"]),
        hand_pose=arrays["hand_pose"].astype(np.float64),
        hand_global_orient=arrays["hand_global_orient"].astype(np.float64),
        hand_transl=arrays["hand_transl"].astype(np.float64),
        hand_betas=(betas if betas.ndim == 1 else betas.reshape(-1, 10)[0]).astype(np.float64),
        hand_scale=float(arrays["hand_scale"]),
        joints3d=arrays["joints3d"].astype(np.float64),
        object_points=arrays.get("object_points"),
        hand_vertices=arrays.get("hand_vertices"),
    )


def save_result(path: str | Path, result: HandObjectState) -> Path:
    """Write a result as ``result.npz`` (a folder gets ``result.npz`` inside)."""
    _require_joints(result, "save_result")
    path = Path(path)
    if path.suffix != ".npz":
        path = path / RESULT_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: v for k, v in result.to_arrays().items() if k != "contact"}
    np.savez(path, **arrays)
    return path


def _require_joints(result: HandObjectState, caller: str) -> None:
    # The 21 world joints are what MPJPE, CD_h and MRRPE are measured on.
    if result.joints3d is None:
        raise ValueError(f"{caller}: the result has no joints3d (a result carries the 21 joints)")


def result_from_initialisation(sequence) -> HandObjectState:
    """The sequence's Stage 1-2 initialisation as a result ("before" tracking).

    ``sequence`` is a folder or an open ``SequenceReader``; joints and vertices come from the
    hand model named in meta.json (`grag_jax.hand.load_hand_model`).
    """
    from ..formats import open_sequence
    from ..hand import load_hand_model, posed_hand

    reader = open_sequence(sequence) if isinstance(sequence, str | Path) else sequence
    init = reader.init()
    model = load_hand_model(reader.meta.hand_model, reader.meta.hand_side, root=reader.root)
    verts, joints = posed_hand(model, init.hand_betas, init.hand_pose, init.hand_global_orient)
    s = float(init.hand_scale)
    # hand_forward's convention: world = s * MANO(...) + transl.
    verts = s * verts + init.hand_transl[:, None]
    joints = s * joints + init.hand_transl[:, None]
    return HandObjectState(
        object_R=np.asarray(init.object_R, np.float64),
        object_t=np.asarray(init.object_t, np.float64),
        object_scale=float(init.object_scale),
        hand_pose=np.asarray(init.hand_pose, np.float64),
        hand_global_orient=np.asarray(init.hand_global_orient, np.float64),
        hand_transl=np.asarray(init.hand_transl, np.float64),
        hand_betas=np.asarray(init.hand_betas, np.float64),
        hand_scale=s,
        joints3d=joints,
        hand_vertices=verts,
    )
