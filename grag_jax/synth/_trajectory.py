"""Motion of a synthetic sequence: the phases of a grasp and the camera path.

Phases, as fractions of the sequence: reach (the hand approaches, the object rests), grasp (the
fingers close), manipulate (hand and object move rigidly together, rotating and translating),
release (the fingers open and the hand withdraws, the object rests at its new pose). Every
motion is eased with a smoothstep so velocities are continuous, as in real manipulation.

Two hands follow one of :data:`SCENARIOS` (`bimanual_schedule`): each hand's distance from its
grasp and its finger closure per frame, and the progress of the object's motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "SCENARIOS",
    "BimanualSchedule",
    "HandSchedule",
    "Phases",
    "bimanual_schedule",
    "phase_schedule",
    "smoothstep",
    "look_at",
    "camera_path",
]

#: The two-hand scenarios: ``handover`` (the right hand holds, the left takes the object over),
#: ``carry`` (both hands hold it throughout while it moves), ``twist`` (the left hand holds, the
#: right grasps the other end and turns the object about its long axis in the left's grip).
SCENARIOS = ("handover", "carry", "twist")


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


def _ramp(t: np.ndarray, start: float, end: float) -> np.ndarray:
    """Smoothstep from 0 at ``start`` to 1 at ``end`` (fractions of the sequence)."""
    return smoothstep((t - start) / (end - start))


@dataclass(frozen=True)
class HandSchedule:
    """One hand's part in a two-hand scenario, per frame.

    ``away``: 0 at its grasp, 1 at its approach / withdrawal offset; ``closed``: its finger
    closure along the grasp's closing path (0 open, 1 closed).
    """

    away: np.ndarray
    closed: np.ndarray

    @property
    def label(self) -> np.ndarray:
        """Per frame 0 reach, 1 grasp, 2 hold, 3 release (the single-hand phase labels)."""
        held = (self.away == 0.0) & (self.closed >= 1.0)
        if not held.any():
            return np.zeros(len(held), np.int64)
        idx = np.arange(len(held))
        first, last = idx[held][0], idx[held][-1]
        before = np.where(self.away > 0.0, 0, 1)
        return np.where(held, 2, np.where(idx < first, before, np.where(idx > last, 3, 2)))


@dataclass(frozen=True)
class BimanualSchedule:
    """A two-hand scenario per frame: each hand's `HandSchedule`, the object's motion progress
    (0 at rest, 1 at the end of its motion) and the hand whose grip the object turns in
    (``twist``: its fingers follow the turning surface; None otherwise)."""

    hands: dict[str, HandSchedule]
    motion: np.ndarray
    holder: str | None


def bimanual_schedule(scenario: str, num_frames: int) -> BimanualSchedule:
    """The per-frame schedule of a two-hand scenario (one of :data:`SCENARIOS`).

    handover: the right hand holds from the first frame; the left approaches (8-32 % of the
    sequence) and closes (32-44 %); both hold; the right opens (60-72 %) and withdraws
    (72-92 %); the object moves throughout. carry: both hold throughout while the object
    moves. twist: the left holds throughout; the right approaches (0-22 %), closes (22-36 %),
    turns the object (38-68 %), opens (70-82 %) and withdraws (84-100 %). As in the single-hand
    release, fingers open before a hand withdraws.
    """
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario {scenario!r}: expected one of {', '.join(SCENARIOS)}")
    t = np.arange(num_frames) / max(num_frames - 1, 1)
    holding = HandSchedule(away=np.zeros(num_frames), closed=np.ones(num_frames))
    if scenario == "handover":
        right = HandSchedule(away=_ramp(t, 0.72, 0.92), closed=1.0 - _ramp(t, 0.60, 0.72))
        left = HandSchedule(away=1.0 - _ramp(t, 0.08, 0.32), closed=_ramp(t, 0.32, 0.44))
        return BimanualSchedule({"left": left, "right": right}, smoothstep(t), None)
    if scenario == "carry":
        return BimanualSchedule({"left": holding, "right": holding}, smoothstep(t), None)
    right = HandSchedule(
        away=1.0 - _ramp(t, 0.0, 0.22) + _ramp(t, 0.84, 1.0),
        closed=_ramp(t, 0.22, 0.36) - _ramp(t, 0.70, 0.82),
    )
    return BimanualSchedule({"left": holding, "right": right}, _ramp(t, 0.38, 0.68), "left")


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
