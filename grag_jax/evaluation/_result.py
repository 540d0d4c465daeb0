"""Reading and writing what the tracker outputs (``result.npz``), and the initialisation seen
as such a result. A result is a `grag_jax.formats.HandObjectState` that carries ``joints3d``
(and optionally ``object_points`` and ``hand_vertices``): the type the tracker returns.

A two-hand result (`HandResults`: one state per side, sharing the object) is stored like the
``init.npz`` of a two-hand sequence folder: the object's keys once and unprefixed, each hand's
keys with its ``left_`` / ``right_`` prefix (`grag_jax.formats.hand_key`), plus a ``hands``
array naming the sides (docs/OUTPUT.md)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..formats import HAND_SIDES, RESULT_FILE, HandObjectState, SequenceReader, hand_key

__all__ = [
    "load_result",
    "load_hand_results",
    "save_result",
    "result_from_initialisation",
    "results_from_initialisation",
    "HandResults",
    "RESULT_KEYS",
    "RESULT_HANDS_KEY",
]

#: A two-hand result: one `HandObjectState` per side (``"left"``, ``"right"``), each holding
#: the shared object and that hand.
HandResults = dict[str, HandObjectState]

#: The key of a two-hand result.npz that names its sides (``np.array(["left", "right"])``).
RESULT_HANDS_KEY = "hands"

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


def _read_result_arrays(path: str | Path) -> tuple[Path, dict[str, np.ndarray]]:
    """The arrays of ``result.npz`` (or of the one in a folder), refusing a missing file and
    a half-published tracker output folder."""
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
        return path, read_npz(path)
    except FormatError as err:
        raise ValueError(str(err)) from None


def _result_sides(path: Path, arrays: dict[str, np.ndarray]) -> tuple[str, ...] | None:
    """The sides of a two-hand result (its ``hands`` array), or None for a single-hand one."""
    if RESULT_HANDS_KEY not in arrays:
        return None
    hands = arrays[RESULT_HANDS_KEY]
    sides = hands.tolist() if hands.dtype.kind == "U" and hands.ndim == 1 else None
    if sides is None or sorted(sides) != list(HAND_SIDES):
        raise ValueError(
            f"{path}: field '{RESULT_HANDS_KEY}' must be {list(HAND_SIDES)}, got {hands.tolist()}"
        )
    return tuple(sorted(sides))


def _state_from_result_arrays(
    path: Path, arrays: dict[str, np.ndarray], side: str | None
) -> HandObjectState:
    """The object and hand ``side``'s state from result arrays (``side`` None: a single-hand
    result's unprefixed keys), checking every key, shape and value; errors name the stored key
    (``left_joints3d``)."""
    from ..formats import select_hand_keys

    plain = select_hand_keys(arrays, side)
    stored = {key: hand_key(key, side) for key in RESULT_KEYS}
    missing = [stored[k] for k in RESULT_KEYS if k not in plain]
    if missing:
        expected = [stored[k] for k in RESULT_KEYS]
        raise ValueError(f"{path}: missing keys {missing} (expected {expected})")
    n = plain["object_R"].shape[0] if plain["object_R"].ndim == 3 else -1
    for key, shape in RESULT_KEYS.items():
        got, name = plain[key].shape, stored[key]
        if shape is None:
            want = (10,) if key == "hand_betas" else ()
            if got != want and not (key == "hand_betas" and got[-1:] == (10,)):
                raise ValueError(f"{path}: field '{name}' has shape {got}, expected {want}")
        elif got != (n,) + shape:
            raise ValueError(f"{path}: field '{name}' has shape {got}, expected {(n,) + shape}")
        if plain[key].dtype.kind not in "fiu":
            raise ValueError(f"{path}: field '{name}' has dtype {plain[key].dtype}, expected float")
        if not np.all(np.isfinite(plain[key])):
            raise ValueError(f"{path}: field '{name}' has non-finite values")
    betas = plain["hand_betas"]
    return HandObjectState(
        object_R=plain["object_R"].astype(np.float64),
        object_t=plain["object_t"].astype(np.float64),
        object_scale=float(plain["object_scale"]),
        hand_pose=plain["hand_pose"].astype(np.float64),
        hand_global_orient=plain["hand_global_orient"].astype(np.float64),
        hand_transl=plain["hand_transl"].astype(np.float64),
        hand_betas=(betas if betas.ndim == 1 else betas.reshape(-1, 10)[0]).astype(np.float64),
        hand_scale=float(plain["hand_scale"]),
        joints3d=plain["joints3d"].astype(np.float64),
        object_points=plain.get("object_points"),
        hand_vertices=plain.get("hand_vertices"),
    )


def load_result(path: str | Path, hand: str | None = None) -> HandObjectState:
    """Read ``result.npz`` (or a folder holding one), checking every key, shape and value.

    A two-hand result needs ``hand`` (``"left"`` or ``"right"``): the object and that hand
    (`load_hand_results` reads both). A single-hand result is returned as it is whatever
    ``hand`` says (it does not store which hand it tracked).

    Raises ``FileNotFoundError`` or ``ValueError`` (the message names the file and field),
    and ``OutputsIncompleteError`` (a ``ValueError``) for a tracker output folder whose
    publication was interrupted.
    """
    path, arrays = _read_result_arrays(path)
    sides = _result_sides(path, arrays)
    if sides is None:
        return _state_from_result_arrays(path, arrays, None)
    if hand not in sides:
        raise ValueError(
            f"{path}: a two-hand result (hands {list(sides)}): give hand= one of them "
            f"(got {hand!r}) or read both with load_hand_results"
        )
    return _state_from_result_arrays(path, arrays, hand)


def load_hand_results(path: str | Path, *, side: str | None = None) -> HandResults:
    """Each hand's result: ``{"left": ..., "right": ...}`` for a two-hand ``result.npz``, every
    state holding the shared object and that hand, checked as `load_result` checks one.

    A single-hand result gives ``{side: state}``: ``side`` names the hand it was tracked for
    (e.g. the sequence's ``hand_side``; the file does not store it), required for such a file.
    """
    path, arrays = _read_result_arrays(path)
    sides = _result_sides(path, arrays)
    if sides is None:
        if side not in HAND_SIDES:
            raise ValueError(
                f"{path}: a single-hand result (no field '{RESULT_HANDS_KEY}'): "
                f"give side= 'left' or 'right' (got {side!r})"
            )
        return {side: _state_from_result_arrays(path, arrays, None)}
    return {s: _state_from_result_arrays(path, arrays, s) for s in sides}


def save_result(path: str | Path, result: HandObjectState | Mapping[str, HandObjectState]) -> Path:
    """Write a result as ``result.npz`` (a folder gets ``result.npz`` inside).

    ``result`` is one state (a single-hand result) or `HandResults`, one state per side
    (``"left"`` and ``"right"``, agreeing on the object): a two-hand result, stored with the
    object's keys once, each hand's keys prefixed with its side, and ``hands``.
    """
    if isinstance(result, HandObjectState):
        _require_joints(result, "save_result")
        arrays = {k: v for k, v in result.to_arrays().items() if k != "contact"}
    else:
        arrays = _two_hand_arrays(result)
    path = Path(path)
    if path.suffix != ".npz":
        path = path / RESULT_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays)
    return path


def _two_hand_arrays(results: Mapping[str, HandObjectState]) -> dict[str, np.ndarray]:
    """The arrays of a two-hand result.npz: the hands' keys prefixed, the object's once."""
    from ..formats import prefix_hand_keys

    if sorted(results) != list(HAND_SIDES):
        raise ValueError(
            f"save_result: a two-hand result has one state per side {list(HAND_SIDES)}, "
            f"got {sorted(results)}"
        )
    out: dict[str, np.ndarray] = {RESULT_HANDS_KEY: np.array(HAND_SIDES)}
    for side in HAND_SIDES:
        _require_joints(results[side], f"save_result (hand {side})")
        plain = {k: v for k, v in results[side].to_arrays().items() if k != "contact"}
        for key, value in prefix_hand_keys(plain, side).items():
            if key in out and not np.array_equal(out[key], value):
                raise ValueError(f"save_result: the hands disagree on the object's {key!r}")
            out[key] = value
    return out


def _require_joints(result: HandObjectState, caller: str) -> None:
    # The 21 world joints are what MPJPE, CD_h and MRRPE are measured on.
    if result.joints3d is None:
        raise ValueError(f"{caller}: the result has no joints3d (a result carries the 21 joints)")


def _open_reader(sequence: str | Path | SequenceReader) -> SequenceReader:
    """``sequence`` as a `grag_jax.formats.SequenceReader`: a folder is opened, a reader (such
    as a hand's view of a two-hand folder) is used as it is."""
    from ..formats import open_sequence

    return open_sequence(sequence) if isinstance(sequence, str | Path) else sequence


def result_from_initialisation(sequence) -> HandObjectState:
    """The sequence's Stage 1-2 initialisation as a result ("before" tracking).

    ``sequence`` is a folder or an open ``SequenceReader``; joints and vertices come from the
    hand model named in meta.json (`grag_jax.hand.load_hand_model`).
    """
    from ..hand import load_hand_model, posed_hand

    reader = _open_reader(sequence)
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


def results_from_initialisation(sequence) -> HandResults:
    """The initialisation of every hand of the sequence, ``{side: state}`` (both sides for a
    two-hand folder, the one ``hand_side`` otherwise): `result_from_initialisation` of each
    hand's view (`grag_jax.formats.SequenceReader.hand_view`)."""
    reader = _open_reader(sequence)
    return {side: result_from_initialisation(reader.hand_view(side)) for side in reader.hands}
