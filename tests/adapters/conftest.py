"""A small synthetic scene written in the upstream tools' own layouts.

The scene: a camera moving around a hand and an object for a few frames. Each upstream
output is written exactly as that tool stores it, from quantities chosen in that tool's own
conventions (Dyn-HaMR's world differs from DA3's; SAM 3D's pose is a PyTorch3D row-vector
layout in PyTorch3D camera axes), together with reference pixels computed in that same
convention, so the tests can check that a known 3D point lands on the same pixel after import.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

H, W = 36, 48  # frame size
h, w = 21, 28  # DA3 processed size (aspect ratio not preserved, as DA3 may do)
FX, FY, CX, CY = 52.0, 50.0, 23.2, 17.9  # full-size intrinsics


def random_rotation(rng) -> np.ndarray:
    return Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()


def small_rotation(rng, deg: float) -> np.ndarray:
    v = rng.normal(size=3)
    return Rotation.from_rotvec(np.deg2rad(deg) * v / np.linalg.norm(v)).as_matrix()


def full_K() -> np.ndarray:
    return np.array([[FX, 0.0, CX], [0.0, FY, CY], [0.0, 0.0, 1.0]])


def processed_K() -> np.ndarray:
    """DA3's intrinsics at (h, w): pixel centres u_p = (u + 0.5) w / W - 0.5."""
    sx, sy = w / W, h / H
    return np.array(
        [[FX * sx, 0.0, (CX + 0.5) * sx - 0.5], [0.0, FY * sy, (CY + 0.5) * sy - 0.5], [0, 0, 1.0]]
    )


def project(K, R, t, X):
    Xc = X @ R.T + t
    return Xc[..., :2] / Xc[..., 2:3] * np.diag(K)[:2] + K[:2, 2]


def write_png(path: Path, image: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    assert cv2.imwrite(str(path), image)


@dataclasses.dataclass
class Scene:
    root: Path
    n: int
    R_wc: np.ndarray  # DA3 world-to-camera
    t_wc: np.ndarray
    A: np.ndarray  # Dyn-HaMR world = A X_da3 + a
    a: np.ndarray
    hand: dict  # Dyn-HaMR parameters (its world)
    sam3d: dict  # PyTorch3D layout per frame
    object_points: np.ndarray  # object-local points of the PLY
    depth_plane: float
    paths: dict


def _write_sam3d_ply(path: Path, points: np.ndarray) -> None:
    from grag_jax.formats import GaussianCloud, write_gaussian_ply

    n = len(points)
    cloud = GaussianCloud(
        means=points.astype(np.float32),
        colors=np.full((n, 3), 0.6, np.float32),
        opacities=np.full(n, 0.8, np.float32),
        scales=np.full((n, 3), 0.004, np.float32),
        rotations=np.tile(np.float32([1, 0, 0, 0]), (n, 1)),
    )
    write_gaussian_ply(path, cloud)


def build_scene(root: Path, *, n: int = 4, seed: int = 0) -> Scene:
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    # DA3 world and cameras: the camera orbits slightly, looking at the origin region.
    base = random_rotation(rng)
    R_wc = np.stack([small_rotation(rng, 5) @ base for _ in range(n)])
    centre = np.array([0.0, 0.0, 0.0])
    t_wc = np.stack([-R @ centre + np.array([0.01 * i, -0.01, 0.5]) for i, R in enumerate(R_wc)])
    # Dyn-HaMR's own world: another rigid frame.
    A, a = random_rotation(rng), rng.normal(size=3)
    R_dh = R_wc @ A.T
    t_dh = t_wc - np.einsum("tij,j->ti", R_dh, a)
    # Hand, in Dyn-HaMR's world: a wrist about 0.45 m in front of each camera.
    wrist_cam = np.array([0.02, 0.01, 0.45])
    cam_center_dh = -np.einsum("tji,tj->ti", R_dh, t_dh)  # camera centres in Dyn-HaMR's world
    transl = np.stack([np.swapaxes(R_dh[i], 0, 1) @ wrist_cam + cam_center_dh[i] for i in range(n)])
    hand = {
        "pose": 0.2 * rng.normal(size=(n, 45)),
        "orient": Rotation.random(n, random_state=seed).as_rotvec(),
        "transl": transl,
        "betas": 0.5 * rng.normal(size=10),
    }
    frames_dir = root / "frames"
    for i in range(n):
        img = rng.integers(0, 255, size=(H, W, 3)).astype(np.uint8)
        write_png(frames_dir / f"{i:05d}.png", img)
    # Masks: object block and hand block touching in frames 0-1, apart in frames 2+.
    for i in range(n):
        obj = np.zeros((H, W), np.uint8)
        hand_m = np.zeros((H, W), np.uint8)
        obj[10:25, 20:34] = 255
        gap = 0 if i < 2 else 6
        hand_m[12:22, 8 : 20 - gap] = 255
        write_png(root / "masks" / "object" / f"{i:04d}.png", obj)
        write_png(root / "masks" / "hand" / f"{i:04d}.png", hand_m)
    # DA3 results: a fronto-parallel plane at z = 0.5 m in every camera, processed size.
    depth_plane = 0.5
    K_p = processed_K()
    extr = np.concatenate([R_wc, t_wc[:, :, None]], axis=2)
    np.savez(
        root / "results.npz",
        depth=np.full((n, h, w), depth_plane, np.float32),
        conf=np.ones((n, h, w), np.float32),
        extrinsics=extr.astype(np.float32),
        intrinsics=np.broadcast_to(K_p, (n, 3, 3)).astype(np.float32),
    )
    # Dyn-HaMR: two tracks, track 0 left, track 1 right (the one to pick).
    b = 2
    other = dict(
        trans=rng.normal(size=(n, 3)),
        root_orient=rng.normal(size=(n, 3)),
        pose=rng.normal(size=(n, 45)),
    )
    np.savez(
        root / "seq_000000_world_results.npz",
        trans=np.stack([other["trans"], hand["transl"]]),
        root_orient=np.stack([other["root_orient"], hand["orient"]]),
        pose_body=np.stack([other["pose"], hand["pose"]]).reshape(b, n, 15, 3),
        betas=np.stack([np.zeros(10), hand["betas"]]),
        is_right=np.array([[0] * n, [1] * n], np.float32),
        cam_R=np.stack([R_dh, R_dh]),
        cam_t=np.stack([t_dh, t_dh]),
        intrins=np.array([FX, FY, CX, CY]),
    )
    # SAM 3D: an object-local point set and a PyTorch3D layout per frame.
    pts = rng.normal(size=(60, 3)) * 0.03
    _write_sam3d_ply(root / "sam3d_gaussians.ply", pts)
    # A slowly turning object (a few degrees per frame), as a tracked object moves at 10 fps.
    r0 = Rotation.random(random_state=seed + 1)
    quats = np.stack(
        [
            (Rotation.from_rotvec([0.05 * i, 0.08 * i, 0.0]) * r0).as_quat(scalar_first=True)
            for i in range(n)
        ]
    )
    trans_p3d = np.stack([[-0.03 + 0.01 * i, 0.02, 0.48] for i in range(n)])  # in front
    scale = np.full((n, 3), 1.3)
    np.savez(root / "sam3d_poses.npz", rotation=quats, translation=trans_p3d, scale=scale)
    sam3d = {"rotation": quats, "translation": trans_p3d, "scale": scale}
    return Scene(
        root=root,
        n=n,
        R_wc=R_wc,
        t_wc=t_wc,
        A=A,
        a=a,
        hand=hand,
        sam3d=sam3d,
        object_points=pts,
        depth_plane=depth_plane,
        paths={
            "frames": frames_dir,
            "object_masks": root / "masks" / "object",
            "hand_masks": root / "masks" / "hand",
            "da3": root / "results.npz",
            "dynhamr": root / "seq_000000_world_results.npz",
            "sam3d_ply": root / "sam3d_gaussians.ply",
            "sam3d_poses": root / "sam3d_poses.npz",
        },
    )


@pytest.fixture
def scene(tmp_path) -> Scene:
    return build_scene(tmp_path / "upstream")


@pytest.fixture(scope="module")
def shared_scene(tmp_path_factory) -> Scene:
    return build_scene(tmp_path_factory.mktemp("upstream"))
