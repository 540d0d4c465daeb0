"""The tracker's output folder: results, loss history, timings and the exact config.

``OUT/result.npz`` holds the tracked sequence in the sequence format's conventions (the keys
of ``init.npz`` plus ``joints3d``, ``loss_history`` and ``window_starts``; a two-hand run's
as `grag_jax.evaluation.save_result` writes both hands, plus the same two); ``OUT/result.json``
a summary with timings; ``OUT/config.toml`` the exact config used; ``OUT/meshes/`` optional
posed meshes. See docs/OUTPUT.md.

The outputs are published as one unit. Everything is first written into a staging folder
inside OUT; then the previous run's manifest ``OUT/outputs.json`` is removed, the staged files
are renamed into place (and files of the previous run that the new one does not write are
deleted), and the new manifest, listing every file with its size and SHA-256, is written
last (the names and the manifest's check live in `grag_jax.formats`). A folder whose
manifest is missing or does not match its files is incomplete, and
`grag_jax.formats.verify_outputs` (used by ``load_result`` and ``eval``) refuses it. Before
anything is written the arrays are checked: a non-finite value is refused naming the field,
the frame and the window, so no output ever holds NaN or infinity.
"""

from __future__ import annotations

import os
import re
import shutil
import uuid
from pathlib import Path

import numpy as np

from ..config import GragConfig, to_toml
from ..formats import (
    CONFIG_FILE,
    OUTPUTS_FORMAT,
    OUTPUTS_MANIFEST,
    RESULT_FILE,
    SUMMARY_FILE,
    file_sha256,
    read_json,
    read_npz,
    write_json,
    write_npz,
)
from ._optimise import window_status

__all__ = [
    "NonFiniteResultError",
    "check_finite_result",
    "publish_outputs",
    "remove_outputs",
    "write_meshes",
    "write_result",
]

MESH_DIR = "meshes"
_STAGING_PREFIX = ".staging-"
_MESH_FILE = re.compile(r"^(hand|object)_\d{6}\.(ply|obj)$")
# Temporary names of `formats.atomic_path` for the files written here.
_TEMP = re.compile(r"^\.(result\.npz|result\.json|config\.toml|outputs\.json)\..+\.tmp\.\w+$")


class NonFiniteResultError(ValueError):
    """A result array holds NaN or infinity; nothing was written."""


def check_finite_result(result, window_starts=None) -> None:
    """Refuse a result with a non-finite value, naming the field, the frame and the window
    (a two-hand result's fields by their stored names: ``left_hand_pose``)."""
    state = result.state
    arrays = state.to_arrays()
    for side, hand_state in (getattr(result, "hand_results", None) or {}).items():
        arrays.update({f"{side}_{k}": v for k, v in hand_state.to_arrays().items()})
    arrays["loss_history"] = np.asarray(result.loss_history, np.float64)
    starts = np.asarray(result.window_starts if window_starts is None else window_starts)
    for key, value in arrays.items():
        value = np.asarray(value)
        if value.dtype.kind not in "fc":
            continue
        bad = ~np.isfinite(value)
        if not bad.any():
            continue
        first = np.argwhere(bad)[0]
        if key == "loss_history":
            where = f"window {int(first[0])}, step {int(first[1]) if first.size > 1 else 0}"
        elif value.ndim >= 1 and value.shape[0] == np.asarray(state.object_t).shape[0]:
            frame = int(first[0])
            window = int(np.searchsorted(starts, frame, side="right") - 1) if starts.size else 0
            where = f"frame {frame} (window {window})"
        else:
            where = "shared value"
        raise NonFiniteResultError(
            f"the result's '{key}' holds {int(bad.sum())} non-finite value(s), first at {where}: "
            "the optimisation diverged there; nothing was written (lower the learning rates "
            "or check that window's inputs)"
        )


def _write_result_files(folder: Path, result, config: GragConfig, extra: dict | None) -> None:
    hands = getattr(result, "hand_results", None)
    if hands is None:
        arrays = result.state.to_arrays()
        two_hand = {}
    else:
        from ..evaluation import save_result

        # A two-hand result.npz as `save_result` writes one (the object once, each hand's
        # keys prefixed), with the tracker's arrays added.
        arrays = read_npz(save_result(folder / RESULT_FILE, hands))
        two_hand = {
            "hands": sorted(hands),
            "hand_scales": {side: float(s.hand_scale) for side, s in sorted(hands.items())},
        }
    arrays["loss_history"] = np.asarray(result.loss_history, np.float64)
    arrays["window_starts"] = np.asarray(result.window_starts, np.int64)
    write_npz(folder / RESULT_FILE, arrays)
    (folder / CONFIG_FILE).write_text(to_toml(config))
    history = np.asarray(result.loss_history)
    summary = {
        "num_frames": int(np.asarray(result.state.object_t).shape[0]),
        "windows": int(history.shape[0]),
        "steps_per_window": int(history.shape[1]) if history.ndim == 2 else 0,
        "object_scale": float(result.state.object_scale),
        "hand_scale": float(result.state.hand_scale),
        "depth_scale": float(result.depth_scale),
        "loss_first_step_mean": float(history[:, 0].mean()),
        "loss_last_step_mean": float(history[:, -1].mean()),
        # What each window's solve did (never worse than its start; see window_status).
        "window_status": getattr(result, "window_status", None)
        or [window_status(h) for h in history],
        "timings": result.timings,
        **two_hand,
        **(extra or {}),
    }
    write_json(folder / SUMMARY_FILE, summary)


def publish_outputs(
    out: str | Path,
    result,
    config: GragConfig,
    *,
    extra: dict | None = None,
    meshes: dict | None = None,
    run_key: str | None = None,
) -> Path:
    """Write and publish every output of a run as one unit; returns ``out/result.npz``.

    ``meshes``: keyword arguments of `write_meshes` (``hand``, ``object_points``, ``fmt``)
    to also write posed meshes. ``run_key``: the run's fingerprint, recorded in the manifest.
    A failure (disk full...) before the final renames leaves the previous outputs as they
    were; one during them leaves no manifest, so the folder reads as incomplete.
    """
    check_finite_result(result)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stage = out / f"{_STAGING_PREFIX}{os.getpid()}-{uuid.uuid4().hex[:8]}"
    stage.mkdir()
    try:
        _write_result_files(stage, result, config, extra)
        if meshes is not None:
            write_meshes(stage, result, **meshes)
        files = sorted(p.relative_to(stage).as_posix() for p in stage.rglob("*") if p.is_file())
        listing = {
            f: {"bytes": (stage / f).stat().st_size, "sha256": file_sha256(stage / f)}
            for f in files
        }
        _fsync_tree(stage)
        remove_outputs(out, keep=set(files), stage=stage)
        for name in files:
            target = out / name
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(stage / name, target)
        write_json(
            out / OUTPUTS_MANIFEST,
            {"format": OUTPUTS_FORMAT, "version": 1, "fingerprint": run_key, "files": listing},
        )
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return out / RESULT_FILE


def _fsync_tree(folder: Path) -> None:
    """Flush staged files to disk before they replace the previous outputs."""
    for path in folder.rglob("*"):
        if path.is_file():
            fd = os.open(path, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)


def remove_outputs(
    out: str | Path, *, keep: set[str] | None = None, stage: Path | None = None
) -> None:
    """Unpublish ``out``: the manifest first, then every output file grag_jax wrote there.

    Only files this module writes are touched (those listed in the manifest, the fixed result
    names, ``meshes/hand_*`` / ``object_*`` and leftover staging and temporary files); files in
    ``keep`` are left for the caller to replace, and the staging folder ``stage`` too.
    """
    out = Path(out)
    keep = keep or set()
    manifest = out / OUTPUTS_MANIFEST
    listed: set[str] = set()
    if manifest.is_file():
        try:
            listed = set(read_json(manifest).get("files", {}))
        except (ValueError, AttributeError):
            listed = set()
    manifest.unlink(missing_ok=True)
    names = listed | {RESULT_FILE, SUMMARY_FILE, CONFIG_FILE}
    mesh_dir = out / MESH_DIR
    if mesh_dir.is_dir():
        names |= {f"{MESH_DIR}/{p.name}" for p in mesh_dir.iterdir() if _MESH_FILE.match(p.name)}
    for name in sorted(names - keep):
        path = out / name
        if path.is_file() and ".." not in Path(name).parts:
            path.unlink()
    if mesh_dir.is_dir() and not any(mesh_dir.iterdir()):
        mesh_dir.rmdir()
    remove_temporaries(out, stage=stage)


def remove_temporaries(out: str | Path, *, stage: Path | None = None) -> None:
    """Remove staging folders (but ``stage``) and temporary files of a killed publication."""
    out = Path(out)
    if not out.is_dir():
        return
    for path in out.iterdir():
        if path.is_dir() and path.name.startswith(_STAGING_PREFIX) and path != stage:
            shutil.rmtree(path, ignore_errors=True)
        elif path.is_file() and _TEMP.match(path.name):
            path.unlink()
    mesh_dir = out / MESH_DIR
    if mesh_dir.is_dir():
        for path in mesh_dir.iterdir():
            if path.is_file() and path.name.startswith(".") and ".tmp" in path.name:
                path.unlink()


def write_result(out: str | Path, result, config: GragConfig, *, extra: dict | None = None) -> Path:
    """Publish a result's files to ``out`` (see `publish_outputs`); returns ``out/result.npz``."""
    return publish_outputs(out, result, config, extra=extra)


def write_meshes(
    out: str | Path,
    result,
    hand,
    object_points: np.ndarray | None = None,
    *,
    every: int = 1,
    fmt: str = "ply",
) -> int:
    """Posed hand meshes (and the posed object point set / mesh) per frame under ``out/meshes``.

    ``object_points`` are object-local vertices (a mesh's, or the Gaussian centres), written
    posed as a point set (vertices, no faces); ``fmt`` "ply" or "obj" is the format of both
    the hand meshes ``hand_XXXXXX.<fmt>`` and the object points ``object_XXXXXX.<fmt>``.
    Returns the number of frames written. Writes plain files: use `publish_outputs` to
    publish them with the result as one unit.
    """
    import trimesh

    from ._models import world_hand

    state = result.state
    folder = Path(out) / MESH_DIR
    folder.mkdir(parents=True, exist_ok=True)
    frames = range(0, len(state.object_t), every)
    sel = np.asarray(frames)
    vertices = np.asarray(
        world_hand(
            hand,
            state.hand_betas,
            state.hand_pose[sel],
            state.hand_global_orient[sel],
            state.hand_transl[sel],
            state.hand_scale,
        ).vertices
    )
    if not np.all(np.isfinite(vertices)):
        raise NonFiniteResultError("posed hand vertices are non-finite; no mesh was written")
    for verts, i in zip(vertices, frames, strict=True):
        mesh = trimesh.Trimesh(verts, hand.faces, process=False)
        mesh.export(folder / f"hand_{i:06d}.{fmt}", file_type=fmt)
        if object_points is not None:
            posed = state.object_scale * object_points @ state.object_R[i].T + state.object_t[i]
            _write_points(folder / f"object_{i:06d}.{fmt}", posed)
    return len(frames)


def _write_points(path: Path, points: np.ndarray) -> None:
    """A point set as a vertex-only PLY or Wavefront OBJ (``v x y z`` lines), by suffix."""
    if path.suffix == ".obj":
        with open(path, "w") as fh:
            fh.write(f"# {len(points)} object points, metres, world frame\n")
            np.savetxt(fh, np.asarray(points, np.float64), fmt="v %.9g %.9g %.9g")
        return
    import trimesh

    trimesh.PointCloud(points).export(path, file_type="ply")
