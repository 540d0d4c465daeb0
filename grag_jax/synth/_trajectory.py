"""Motion of a synthetic sequence: the phases of a grasp and the camera path.

Phases, as fractions of the sequence: reach (the hand approaches, the object rests), grasp (the
fingers close), manipulate (hand and object move rigidly together, rotating and translating),
release (the fingers open and the hand withdraws, the object rests at its new pose). Every
motion is eased with a smoothstep so velocities are continuous, as in real manipulation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["Phases", "phase_schedule", "smoothstep", "look_at", "camera_path"]


def smoothstep(x: np.ndarray) -> np.ndarray:
    """3x^2 - 2x^3 on [0, 1], clamped outside."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass(frozen=True)
class Phases:
    """Per-frame progress in each phase, each in [0, 1] (0 before the phase, 1 after it)."""

    reach: np.ndarray
    grasp: np.ndarray
    manipulate: np.ndarray
    release: np.ndarray
    label: np.ndarray  # 0 reach, 1 grasp, 2 manipulate, 3 release


def phase_schedule(
    num_frames: int, fractions: tuple[float, float, float, float] = (0.2, 0.15, 0.5, 0.15)
) -> Phases:
    """Split ``num_frames`` into the four phases with the given relative lengths."""
    f = np.asarray(fractions, dtype=np.float64)
    f = f / f.sum()
    edges = np.concatenate([[0.0], np.cumsum(f)])
    x = (np.arange(num_frames) + 0.5) / max(num_frames, 1)
    prog = [
        np.clip((x - a) / (b - a), 0.0, 1.0) for a, b in zip(edges[:-1], edges[1:], strict=True)
    ]
    label = np.clip(np.searchsorted(edges[1:-1], x, side="right"), 0, 3)
    # Reach and release start and end exactly at rest so the first/last frame are static poses.
    t = np.arange(num_frames) / max(num_frames - 1, 1)
    prog[0] = np.clip(t / max(edges[1], 1e-9), 0.0, 1.0)
    prog[3] = np.clip((t - edges[3]) / max(1.0 - edges[3], 1e-9), 0.0, 1.0)
    return Phases(*(smoothstep(p) for p in prog), label=label)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera (R_wc, t_wc), OpenCV axes: z towards ``target``, y down (against ``up``)."""
    z = np.asarray(target, np.float64) - np.asarray(eye, np.float64)
    z /= np.linalg.norm(z)
    x = np.cross(z, -np.asarray(up, np.float64))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R_wc = np.stack([x, y, z])
    return R_wc, -R_wc @ np.asarray(eye, np.float64)


def camera_path(
    rng: np.random.Generator,
    num_frames: int,
    kind: str,
    target: np.ndarray,
    *,
    distance: float,
    azimuth_deg: float,
    elevation_deg: float,
    sweep_deg: float = 25.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Camera poses (R_wc [T, 3, 3], t_wc [T, 3]) around ``target`` in a z-up scene frame.

    ``kind``: ``static`` (fixed), ``orbit`` (a smooth sweep of ``sweep_deg`` in azimuth with a
    gentle change of elevation and distance) or ``handheld`` (a slower orbit plus smooth
    translational and rotational shake, as a hand-held or head-mounted camera).
    """
    if kind not in ("static", "orbit", "handheld"):
        raise ValueError(f"camera motion {kind!r}: expected static, orbit or handheld")
    s = np.linspace(0.0, 1.0, num_frames)
    az = np.full(num_frames, azimuth_deg)
    el = np.full(num_frames, elevation_deg)
    dist = np.full(num_frames, distance)
    shake_t = np.zeros((num_frames, 3))
    shake_r = np.zeros((num_frames, 3))
    if kind == "orbit":
        az = az + sweep_deg * (smoothstep(s) - 0.5)
        el = el + 6.0 * np.sin(np.pi * s)
        dist = dist * (1.0 + 0.06 * np.sin(2 * np.pi * s))
    elif kind == "handheld":
        from ._noise import smooth_noise

        az = az + 0.5 * sweep_deg * (smoothstep(s) - 0.5)
        el = el + 4.0 * np.sin(np.pi * s)
        shake_t = smooth_noise(rng, num_frames, 3, 0.01, 3.0)
        shake_r = smooth_noise(rng, num_frames, 3, np.radians(1.5), 3.0)
    a, e = np.radians(az), np.radians(el)
    eye = np.asarray(target)[None] + dist[:, None] * np.stack(
        [np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=1
    )
    R = np.empty((num_frames, 3, 3))
    t = np.empty((num_frames, 3))
    up = np.array([0.0, 0.0, 1.0])
    for i in range(num_frames):
        Ri, _ = look_at(eye[i] + shake_t[i], target, up)
        Ri = Rotation.from_rotvec(shake_r[i]).as_matrix() @ Ri
        R[i] = Ri
        t[i] = -Ri @ (eye[i] + shake_t[i])
    return R, t
