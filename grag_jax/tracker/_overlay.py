"""Pictures of tracking results: tracked hand and object drawn on frames, error plots."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np

from ..formats import HandObjectState, SequenceReader, atomic_path, write_png
from ..hand import HAND_BONES

__all__ = ["draw_tracking", "overlay_montage", "plot_errors"]


def _project(K, R_wc, t_wc, points):
    cam = points @ R_wc.T + t_wc
    z = cam[:, 2]
    ok = z > 1e-6
    uv = (cam @ K.T)[:, :2] / np.where(ok, z, 1.0)[:, None]
    return uv, ok


def _draw_skeleton(img, K, R_wc, t_wc, joints, color) -> None:
    """The 21-joint skeleton of world ``joints`` [21, 3] drawn into ``img`` (in place)."""
    juv, jok = _project(K, R_wc, t_wc, joints)
    pts = np.round(juv).astype(int)
    for a, b in HAND_BONES:
        if jok[a] and jok[b]:
            cv2.line(img, tuple(pts[a]), tuple(pts[b]), color, 1, cv2.LINE_AA)


def draw_tracking(
    rgb: np.ndarray,
    K: np.ndarray,
    R_wc: np.ndarray,
    t_wc: np.ndarray,
    state: HandObjectState,
    frame: int,
    object_points: np.ndarray,
    *,
    color_object=(255, 200, 0),
    color_hand=(0, 255, 255),
    label: str | None = None,
    other_hands: Sequence[np.ndarray] = (),
    color_other_hand=(0, 140, 150),
) -> np.ndarray:
    """Frame with the posed object points and the 21-joint hand skeleton of ``state``.

    ``other_hands`` are the world joints [N, 21, 3] of further hands (the second hand of a
    two-hand result), drawn in ``color_other_hand``, a darker shade, to tell them apart.
    """
    img = rgb.copy()
    posed = state.object_scale * object_points @ state.object_R[frame].T + state.object_t[frame]
    uv, ok = _project(K, R_wc, t_wc, posed)
    for u, v in np.round(uv[ok]).astype(int):
        if 0 <= u < img.shape[1] and 0 <= v < img.shape[0]:
            img[v, u] = color_object
    if state.joints3d is not None:
        _draw_skeleton(img, K, R_wc, t_wc, state.joints3d[frame], color_hand)
    for joints in other_hands:
        _draw_skeleton(img, K, R_wc, t_wc, joints[frame], color_other_hand)
    if label:
        cv2.putText(
            img, label, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA
        )
    return img


def overlay_montage(
    reader: SequenceReader,
    states: Mapping[str, HandObjectState | Mapping[str, HandObjectState]],
    object_points: np.ndarray,
    out_png: str | Path,
    *,
    num_frames: int = 4,
) -> Path:
    """A grid: one row per state (e.g. "init", "tracked"), ``num_frames`` evenly spaced frames.

    A state may be a two-hand result (side -> state, sharing the object): its ``hand_side``
    hand is drawn as a single-hand state's, the other hand's skeleton in a darker shade.
    """
    n = reader.num_frames
    frames = np.unique(np.linspace(0, n - 1, num_frames).round().astype(int))
    rows = []
    for name, entry in states.items():
        if isinstance(entry, HandObjectState):
            state, others = entry, []
        else:
            side = reader.meta.hand_side if reader.meta.hand_side in entry else sorted(entry)[0]
            state = entry[side]
            others = [s.joints3d for k, s in entry.items() if k != side and s.joints3d is not None]
        tiles = []
        for i in frames:
            batch = reader.frames(int(i), 1)
            tiles.append(
                draw_tracking(
                    batch.rgb[0],
                    batch.K[0],
                    batch.R_wc[0],
                    batch.t_wc[0],
                    state,
                    int(i),
                    object_points,
                    label=f"{name} {i}",
                    other_hands=others,
                )
            )
        rows.append(np.concatenate(tiles, axis=1))
    write_png(out_png, np.concatenate(rows, axis=0))
    return Path(out_png)


def plot_errors(
    per_frame: dict[str, dict[str, list]],
    out_png: str | Path,
    keys=("cd_h_sq_cm2", "rot_err_deg", "trans_err_mm", "mpjpe_mm"),
) -> Path:
    """Per-frame error curves of several results (``{name: report["per_frame"]}``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in keys if all(k in pf for pf in per_frame.values())]
    fig, axes = plt.subplots(len(keys), 1, figsize=(7, 2.2 * len(keys)), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, key in zip(axes, keys, strict=True):
        for name, pf in per_frame.items():
            ax.plot(np.asarray(pf[key], float), label=name)
        ax.set_ylabel(key)
        ax.grid(alpha=0.3)
    axes[0].legend()
    axes[-1].set_xlabel("frame")
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
    return Path(out_png)
