"""The tracker's output folder: results, loss history, timings and the exact config.

``OUT/result.npz`` holds the tracked sequence in the sequence format's conventions (the keys
of ``init.npz`` plus ``joints3d``, ``loss_history`` and ``window_starts``); ``OUT/result.json``
a summary with timings; ``OUT/config.toml`` the exact config used; ``OUT/meshes/`` optional
posed meshes. Every file is written atomically. See docs/OUTPUT.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..config import GragConfig, to_toml
from ..formats import atomic_path, write_json, write_npz
from ._optimise import window_status

__all__ = ["write_meshes", "write_result"]

RESULT_FILE = "result.npz"
SUMMARY_FILE = "result.json"
CONFIG_FILE = "config.toml"


def write_result(out: str | Path, result, config: GragConfig, *, extra: dict | None = None) -> Path:
    """Write a `TrackResult` to ``out`` (created if needed); returns ``out/result.npz``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    arrays = result.state.to_arrays()
    arrays["loss_history"] = np.asarray(result.loss_history, np.float64)
    arrays["window_starts"] = np.asarray(result.window_starts, np.int64)
    write_npz(out / RESULT_FILE, arrays)
    with atomic_path(out / CONFIG_FILE) as tmp:
        tmp.write_text(to_toml(config))
    history = np.asarray(result.loss_history)
    summary = {
        "num_frames": int(np.asarray(result.state.object_t).shape[0]),
        "windows": int(history.shape[0]),
        "steps_per_window": int(history.shape[1]) if history.ndim == 2 else 0,
        "object_scale": float(result.state.object_scale),
        "hand_scale": float(result.state.hand_scale),
        "loss_first_step_mean": float(history[:, 0].mean()),
        "loss_last_step_mean": float(history[:, -1].mean()),
        # What each window's solve did (never worse than its start; see window_status).
        "window_status": [window_status(h) for h in history],
        "timings": result.timings,
        **(extra or {}),
    }
    write_json(out / SUMMARY_FILE, summary)
    return out / RESULT_FILE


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

    ``object_points`` are object-local vertices (a mesh's, or the Gaussian centres); with
    ``fmt`` "ply" or "obj". Returns the number of frames written.
    """
    import trimesh

    from ._models import world_hand

    state = result.state
    folder = Path(out) / "meshes"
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
    for verts, i in zip(vertices, frames, strict=True):
        mesh = trimesh.Trimesh(verts, hand.faces, process=False)
        with atomic_path(folder / f"hand_{i:06d}.{fmt}") as tmp:
            mesh.export(tmp, file_type=fmt)
        if object_points is not None:
            posed = state.object_scale * object_points @ state.object_R[i].T + state.object_t[i]
            cloud = trimesh.PointCloud(posed)
            with atomic_path(folder / f"object_{i:06d}.ply") as tmp:
                cloud.export(tmp, file_type="ply")
    return len(frames)
