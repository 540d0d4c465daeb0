"""Host-side rigging helpers shared by every hand source (procedural, MANO, glTF).

- `regressor_row`: joint-regressor weights on a few vertices that reproduce a given joint
  exactly at rest and move it with the surrounding surface under shape changes.
- `geometric_contact_zones`: contact zones derived from geometry and skinning, for any
  topology. The paper uses the MANO contact regions of ObMan (Hasson et al. 2019); their vertex
  lists are not redistributable with this project, so zones are defined here as the palmar-side
  skin of the middle and distal phalanges of the four fingers, the pad side of the thumb's two
  phalanges, and the palmar skin of the palm proper (excluding the wrist stub). On MANO's
  topology this selects the same anatomical regions as ObMan's zones (fingertip pads, finger
  palmar surfaces, palm) without being vertex-for-vertex identical.
"""

from __future__ import annotations

import numpy as np

from ..geometry import vertex_normals
from ._model import FINGER_JOINTS, FINGER_NAMES


def regressor_row(vertices: np.ndarray, candidates: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Weights on ``candidates`` closest to uniform with ``sum w = 1`` and ``sum w v = target``.

    The minimum-norm correction of the uniform average (a KKT solve), so the joint equals
    ``target`` exactly at rest and follows the candidate vertices when they move.
    """
    v = np.asarray(vertices, dtype=np.float64)[candidates]
    n = len(candidates)
    w0 = np.full(n, 1.0 / n)
    a = np.concatenate([v.T, np.ones((1, n))], axis=0)
    b = np.concatenate([np.asarray(target, dtype=np.float64), [1.0]])
    w = w0 + a.T @ np.linalg.solve(a @ a.T + 1e-14 * np.eye(4), b - a @ w0)
    return w


def palmar_direction(joints16: np.ndarray, side: str) -> np.ndarray:
    """Unit normal of the palm plane pointing out of the palm, from the rest joints."""
    j = np.asarray(joints16, dtype=np.float64)
    n = np.cross(j[1] - j[0], j[7] - j[0])  # index1 - wrist, pinky1 - wrist
    n = n / np.linalg.norm(n)
    return n if side == "right" else -n


def geometric_contact_zones(
    vertices: np.ndarray,
    faces: np.ndarray,
    weights: np.ndarray,
    joints16: np.ndarray,
    side: str,
    *,
    finger_cos: float = 0.3,
    palm_cos: float = 0.6,
) -> dict[str, np.ndarray]:
    """Contact-zone vertex ids per region ("thumb" .. "pinky", "palm") of a rest hand.

    A vertex belongs to a finger zone when its dominant skinning joint is that finger's middle
    or distal joint and its normal points to the pad side (cosine above ``finger_cos``); to the
    palm zone when it is wrist-dominated, faces palmar (cosine above ``palm_cos``) and lies
    between 30 % and 95 % of the way from the wrist to the middle knuckle.
    """
    v = np.asarray(vertices, dtype=np.float64)
    j = np.asarray(joints16, dtype=np.float64)
    normals = vertex_normals(v, faces)
    dominant = np.argmax(np.asarray(weights), axis=1)
    palmar = palmar_direction(j, side)
    zones: dict[str, np.ndarray] = {}
    for finger, name in zip(FINGER_JOINTS, FINGER_NAMES, strict=True):
        j1, j2, j3 = finger
        if name == "thumb":
            # The thumb pad faces the fingers rather than the palm normal.
            bone = j[j3] - j[j2]
            bone /= np.linalg.norm(bone)
            toward = j[1] - j[j3]
            toward /= np.linalg.norm(toward)
            pad = toward + palmar
            pad -= bone * (pad @ bone)
            pad /= np.linalg.norm(pad)
        else:
            pad = palmar
        sel = np.isin(dominant, (j2, j3)) & (normals @ pad > finger_cos)
        zones[name] = np.flatnonzero(sel)
    axis = j[4] - j[0]
    length = np.linalg.norm(axis)
    along = (v - j[0]) @ (axis / length) / length
    sel = (dominant == 0) & (normals @ palmar > palm_cos) & (along > 0.3) & (along < 0.95)
    zones["palm"] = np.flatnonzero(sel)
    return zones


def contact_ids_from_zones(zones: dict[str, np.ndarray]) -> tuple[int, ...]:
    """The union of all zones as a sorted tuple of vertex ids."""
    ids = np.unique(np.concatenate([np.asarray(z, dtype=np.int64) for z in zones.values()]))
    return tuple(int(i) for i in ids)
