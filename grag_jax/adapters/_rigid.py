"""Frame changes for imported poses: cameras between worlds, MANO and object poses, P matrices.

MANO parameters under a rigid change of world ``X' = Q X + q``: the hand is
``V = s (R_g (V0 - J0) + J0) + tau`` (rotation about the rest wrist joint J0, scale s about the
model origin, translation last), so ``Q V + q`` has the same form with

    R_g' = Q R_g,   tau' = Q tau + q + s (Q J0 - J0).

Objects (``X = s R x + t``) change as ``R' = Q R``, ``t' = Q t + q``.
"""

from __future__ import annotations

import numpy as np

from ._frames import AdapterError

__all__ = [
    "camera_change",
    "decompose_projection",
    "rotation_matrix",
    "rotation_vector",
    "transform_mano",
]


def rotation_matrix(omega: np.ndarray) -> np.ndarray:
    """Rodrigues: axis-angle (…, 3) to rotation matrices (…, 3, 3), float64."""
    from scipy.spatial.transform import Rotation

    omega = np.asarray(omega, np.float64)
    return Rotation.from_rotvec(omega.reshape(-1, 3)).as_matrix().reshape(omega.shape[:-1] + (3, 3))


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (…, 3, 3) to axis-angle (…, 3), float64."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, np.float64)
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(R.shape[:-2] + (3,))


def camera_change(
    R_a: np.ndarray, t_a: np.ndarray, R_b: np.ndarray, t_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame ``(Q, q)`` taking world A to world B when both see the same camera.

    With world-to-camera extrinsics ``X_c = R_a X_a + t_a = R_b X_b + t_b`` the change is
    ``X_b = R_b^T R_a X_a + R_b^T (t_a - t_b)``.
    """
    Rb_T = np.swapaxes(R_b, -1, -2)
    Q = Rb_T @ R_a
    q = np.einsum("...ij,...j->...i", Rb_T, t_a - t_b)
    return Q, q


def transform_mano(
    global_orient: np.ndarray,
    transl: np.ndarray,
    Q: np.ndarray,
    q: np.ndarray,
    rest_wrist: np.ndarray,
    scale: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """MANO ``(global_orient, transl)`` after the world change ``X' = Q X + q`` (module docs)."""
    R = rotation_matrix(global_orient)
    new_orient = rotation_vector(Q @ R)
    j0 = np.asarray(rest_wrist, np.float64)
    rotated_j0 = np.einsum("...ij,j->...i", Q, j0)
    new_transl = np.einsum("...ij,...j->...i", Q, transl) + q + scale * (rotated_j0 - j0)
    return new_orient, new_transl


def decompose_projection(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``P = K [R | t]`` (3x4 or 4x4, any overall scale) into K (fx, fy > 0), R (det +1) and t.

    RQ decomposition of the left 3x3 block; signs are fixed so K has a positive diagonal, and
    the overall sign of P so that det R = +1 (a projection matrix is defined up to scale).
    """
    from scipy.linalg import rq

    P = np.asarray(P, np.float64)[:3, :4]
    M = P[:, :3]
    if abs(np.linalg.det(M)) < 1e-12:
        raise AdapterError("projection matrix has a singular 3x3 block")
    if np.linalg.det(M) < 0:
        P = -P
        M = -M
    K, R = rq(M)
    signs = np.diag(np.sign(np.diag(K)))
    K = K @ signs
    R = signs @ R
    t = np.linalg.solve(K, P[:, 3])  # K here is lambda K_true, P[:, 3] = lambda K_true t
    K = K / K[2, 2]
    return K, R, t
