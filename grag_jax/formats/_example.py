"""A minimal valid sequence built from simple shapes, for tests and I/O benchmarks.

It is not a rendering (see ``grag_jax.synth`` for realistic synthetic sequences with ground
truth): a disc-shaped object and a box-shaped hand, static camera, constant depth planes.
It exercises every file of the format at any size and length, streaming frame by frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._gaussian_ply import GaussianCloud
from ._layout import HandObjectState, SequenceMeta
from ._sequence import SequenceWriter


def example_gaussians(num: int = 256, radius: float = 0.05, seed: int = 0) -> GaussianCloud:
    """Gaussians on a sphere of ``radius`` metres, coloured by position."""
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(num, 3))
    points *= radius / np.linalg.norm(points, axis=1, keepdims=True)
    return GaussianCloud(
        means=points.astype(np.float32),
        colors=(0.5 + 0.5 * points / radius).astype(np.float32),
        opacities=np.full(num, 0.9, np.float32),
        scales=np.full((num, 3), radius / 10, np.float32),
        rotations=np.tile(np.array([1.0, 0, 0, 0], np.float32), (num, 1)),
    )


def write_example_sequence(
    root: str | Path,
    num_frames: int = 16,
    width: int = 64,
    height: int = 48,
    *,
    fps: float = 10.0,
    overwrite: bool = False,
    seed: int = 0,
) -> Path:
    """Stream a valid example sequence of ``num_frames`` frames to ``root``."""
    rng = np.random.default_rng(seed)
    meta = SequenceMeta(
        num_frames=num_frames, fps=fps, width=width, height=height, source={"importer": "example"}
    )
    fx = fy = 1.2 * width
    K = np.tile(
        np.array([[fx, 0, (width - 1) / 2], [0, fy, (height - 1) / 2], [0, 0, 1.0]]),
        (num_frames, 1, 1),
    )
    R_wc = np.tile(np.eye(3), (num_frames, 1, 1))
    t_wc = np.zeros((num_frames, 3))
    vv, uu = np.mgrid[0:height, 0:width]
    phase = np.linspace(0, 2 * np.pi, num_frames, endpoint=False)
    object_t = np.stack([0.05 * np.cos(phase), 0.03 * np.sin(phase), np.full(num_frames, 0.6)], 1)
    hand_t = object_t + np.array([0.06, 0.0, 0.02])
    with SequenceWriter(root, meta, overwrite=overwrite) as writer:
        for i in range(num_frames):
            centre = K[i] @ (object_t[i] / object_t[i, 2])
            r_px = fx * 0.05 / object_t[i, 2]
            obj = (uu - centre[0]) ** 2 + (vv - centre[1]) ** 2 < r_px**2
            hand_c = K[i] @ (hand_t[i] / hand_t[i, 2])
            hand = (np.abs(uu - hand_c[0]) < 0.4 * r_px) & (np.abs(vv - hand_c[1]) < r_px)
            obj &= ~hand
            rgb = np.zeros((height, width, 3), np.uint8)
            rgb[obj] = (200, 60, 40)
            rgb[hand] = (220, 180, 150)
            rgb[~(obj | hand)] = rng.integers(0, 40, size=(int((~(obj | hand)).sum()), 3))
            depth = np.full((height, width), 1.5, np.float32)
            depth[obj] = object_t[i, 2]
            depth[hand] = hand_t[i, 2]
            writer.write_frame(i, rgb, obj, hand, depth)
        writer.write_cameras(K, R_wc, t_wc)
        joints3d = hand_t[:, None, :] + rng.normal(scale=0.01, size=(num_frames, 21, 3))
        uvw = np.einsum("nij,nkj->nki", K, joints3d)
        writer.write_joints2d(uvw[..., :2] / uvw[..., 2:], np.full((num_frames, 21), 0.9))
        writer.write_contact(flags=(np.arange(num_frames) >= num_frames // 4).astype(float))
        writer.write_init(
            HandObjectState(
                object_R=np.tile(np.eye(3), (num_frames, 1, 1)),
                object_t=object_t,
                object_scale=1.0,
                hand_pose=np.zeros((num_frames, 45)),
                hand_global_orient=np.zeros((num_frames, 3)),
                hand_transl=hand_t,
                hand_betas=np.zeros(10),
                hand_scale=1.0,
            )
        )
        writer.write_gaussians(example_gaussians())
    return Path(root)
