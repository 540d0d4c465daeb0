"""Dyn-HaMR ``*_world_results.npz``: the MANO world trajectory of each hand, and its cameras.

What is read (``np.load``, no pickles), B tracks of T frames:

* ``trans`` (B, T, 3), ``root_orient`` (B, T, 3): MANO translation and global orientation
  (axis-angle) in Dyn-HaMR's world frame;
* ``pose_body`` (B, T, 45) or (B, T, 15, 3): articulation in the flat-hand convention
  (no ``hands_mean`` added), which is this project's convention, so it is copied unchanged;
* ``betas`` (B, 10) or (B, T, 10) (averaged over T: the format has one shape per sequence);
* ``is_right`` (B, T) or (B,): handedness per track; the track of the requested hand is the
  one whose frames are mostly of that side (or ``track=`` picks one);
* ``cam_R`` (B, T, 3, 3) or (T, 3, 3), ``cam_t`` (B, T, 3) or (T, 3): world-to-camera,
  ``X_cam = cam_R X_world + cam_t`` with ``cam_t`` already multiplied by Dyn-HaMR's
  ``world_scale``, so hand and camera share units (metres, MANO being metric);
* ``intrins`` (4,), (T, 4) or (B, T, 4): ``fx, fy, cx, cy`` in pixels of the input frames.

Dyn-HaMR tracks every hand it detects, so a bimanual video gives (at least) two tracks, one
per hand; `read_dynhamr` reads one of them, `read_dynhamr_hands` one per requested side, each
chosen by its ``is_right`` flags (mostly 1: right, mostly 0: left) and converted the same way.
A left track's parameters are taken as those of the left hand model, as the single-hand import
of a left hand takes them (no mirroring is applied).

MANO's global rotation turns the hand about its rest wrist joint and ``trans`` is added last,
which is what `grag_jax.hand.hand_forward` does, so the parameters carry over as they are.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ._frames import AdapterError

__all__ = ["DynHamrTrack", "read_dynhamr", "read_dynhamr_hands"]


@dataclasses.dataclass(frozen=True)
class DynHamrTrack:
    """One hand track of a Dyn-HaMR world result."""

    pose: np.ndarray
    """(T, 45) articulation, flat-hand convention."""
    global_orient: np.ndarray
    """(T, 3) axis-angle, Dyn-HaMR world."""
    transl: np.ndarray
    """(T, 3) metres, Dyn-HaMR world."""
    betas: np.ndarray
    """(10,) shape."""
    K: np.ndarray
    """(T, 3, 3) intrinsics."""
    R_wc: np.ndarray
    """(T, 3, 3) world-to-camera rotation."""
    t_wc: np.ndarray
    """(T, 3) world-to-camera translation, metres."""
    side: str
    """"right" or "left"."""
    track: int
    """Index of the track in the file."""


def _per_track(arr: np.ndarray, b: int, t: int, tail: tuple, name: str, path: Path) -> np.ndarray:
    """Broadcast an array stored per frame (T, ...) or per track (B, T, ...) to (B, T, ...)."""
    if arr.shape == (b, t) + tail:
        return arr
    if arr.shape == (t,) + tail:
        return np.broadcast_to(arr, (b, t) + tail)
    raise AdapterError(
        f"{path}: field '{name}' must be {(b, t) + tail} or {(t,) + tail}, got {arr.shape}"
    )


def _load(path: Path) -> dict[str, np.ndarray]:
    """The arrays of a world-results file, checked and brought to per-track shapes: ``trans``,
    ``root_orient`` (B, T, 3), ``pose_body`` (B, T, 45), ``betas`` (B, 10), ``cam_R``
    (B, T, 3, 3), ``cam_t`` (B, T, 3), ``intrins`` (B, T, 4) and ``right_fraction`` (B,), the
    share of each track's frames flagged right (NaN without ``is_right``)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError as err:
        raise AdapterError(f"{path}: file not found") from err
    except (ValueError, OSError) as err:
        raise AdapterError(
            f"{path}: not a readable NPZ of arrays ({err}); pickled entries are not read"
        ) from err
    for key in ("trans", "root_orient", "pose_body", "betas", "cam_R", "cam_t", "intrins"):
        if key not in arrays:
            raise AdapterError(f"{path}: missing field '{key}' (have {sorted(arrays)})")
    trans = np.asarray(arrays["trans"], np.float64)
    if trans.ndim != 3 or trans.shape[-1] != 3:
        raise AdapterError(f"{path}: field 'trans' must be (B, T, 3), got {trans.shape}")
    b, t = trans.shape[:2]
    root = np.asarray(arrays["root_orient"], np.float64)
    if root.shape != (b, t, 3):
        raise AdapterError(f"{path}: field 'root_orient' must be {(b, t, 3)}, got {root.shape}")
    pose = np.asarray(arrays["pose_body"], np.float64)
    if pose.shape == (b, t, 15, 3):
        pose = pose.reshape(b, t, 45)
    if pose.shape != (b, t, 45):
        raise AdapterError(f"{path}: field 'pose_body' must be {(b, t, 45)}, got {pose.shape}")
    betas = np.asarray(arrays["betas"], np.float64)
    if betas.shape == (b, t, 10):
        betas = betas.mean(axis=1)
    if betas.shape != (b, 10):
        raise AdapterError(f"{path}: field 'betas' must be {(b, 10)}, got {betas.shape}")
    if "is_right" in arrays:
        is_right = np.asarray(arrays["is_right"], np.float64)
        if is_right.shape == (b,):
            is_right = np.broadcast_to(is_right[:, None], (b, t))
        if is_right.shape != (b, t):
            raise AdapterError(f"{path}: field 'is_right' must be {(b, t)}, got {is_right.shape}")
        right_fraction = is_right.mean(axis=1)
    else:
        right_fraction = np.full(b, np.nan)
    intr = np.asarray(arrays["intrins"], np.float64)
    if intr.shape == (4,):
        intr = np.broadcast_to(intr, (b, t, 4))
    return {
        "trans": trans,
        "root_orient": root,
        "pose_body": pose,
        "betas": betas,
        "right_fraction": right_fraction,
        "cam_R": _per_track(np.asarray(arrays["cam_R"], np.float64), b, t, (3, 3), "cam_R", path),
        "cam_t": _per_track(np.asarray(arrays["cam_t"], np.float64), b, t, (3,), "cam_t", path),
        "intrins": _per_track(intr, b, t, (4,), "intrins", path),
    }


def _pick_track(data: dict[str, np.ndarray], hand_side: str, track: int | None, path: Path) -> int:
    """The index of ``hand_side``'s track: ``track`` when given (range-checked), else the most
    consistently labelled track whose frames are mostly of that side."""
    if hand_side not in ("right", "left"):
        raise AdapterError(f"hand_side must be 'right' or 'left', got {hand_side!r}")
    b = data["trans"].shape[0]
    if track is not None:
        if not 0 <= track < b:
            raise AdapterError(f"{path}: track {track} out of range (the file has {b} tracks)")
        return int(track)
    right_fraction = data["right_fraction"]
    wanted = right_fraction > 0.5 if hand_side == "right" else right_fraction < 0.5
    candidates = np.flatnonzero(wanted)
    if candidates.size == 0:
        raise AdapterError(
            f"{path}: no {hand_side}-hand track (field 'is_right' per track: "
            f"{np.round(right_fraction, 2).tolist()}); pass a track index"
        )
    score = right_fraction[candidates] if hand_side == "right" else -right_fraction[candidates]
    return int(candidates[np.argmax(score)])


def _track(data: dict[str, np.ndarray], track: int, hand_side: str) -> DynHamrTrack:
    """Track ``track`` of loaded arrays, as the hand ``hand_side``."""
    t = data["trans"].shape[1]
    fx, fy, cx, cy = (data["intrins"][track, :, i] for i in range(4))
    K = np.zeros((t, 3, 3))
    K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = fx, fy, cx, cy, 1.0
    return DynHamrTrack(
        pose=data["pose_body"][track].copy(),
        global_orient=data["root_orient"][track].copy(),
        transl=data["trans"][track].copy(),
        betas=data["betas"][track].copy(),
        K=K,
        R_wc=np.array(data["cam_R"][track]),
        t_wc=np.array(data["cam_t"][track]),
        side=hand_side,
        track=track,
    )


def read_dynhamr(
    path: str | Path, *, hand_side: str = "right", track: int | None = None
) -> DynHamrTrack:
    """Read the track of ``hand_side`` (or track number ``track``) from a world-results file."""
    path = Path(path)
    data = _load(path)
    return _track(data, _pick_track(data, hand_side, track, path), hand_side)


def read_dynhamr_hands(
    path: str | Path,
    *,
    hands: Sequence[str] = ("left", "right"),
    tracks: Mapping[str, int] | None = None,
) -> dict[str, DynHamrTrack]:
    """Read one track per hand of ``hands`` from a world-results file: ``{side: track}``.

    Each side's track is chosen as `read_dynhamr` chooses it (by ``is_right``), or given in
    ``tracks`` (``{"left": 0, "right": 1}``, a side may be left out). Two sides resolving to
    the same track are an error: one Dyn-HaMR track is one hand.
    """
    path = Path(path)
    tracks = dict(tracks or {})
    unknown = sorted(set(tracks) - set(hands))
    if unknown:
        raise AdapterError(f"{path}: tracks given for {unknown}, not among the hands {list(hands)}")
    data = _load(path)
    picked = {side: _pick_track(data, side, tracks.get(side), path) for side in hands}
    if len(set(picked.values())) < len(picked):
        raise AdapterError(f"{path}: the hands {picked} share one track (field 'is_right')")
    return {side: _track(data, index, side) for side, index in picked.items()}
