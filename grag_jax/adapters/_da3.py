"""Depth Anything 3 ``results.npz``: depth, cameras, and the pointmaps derived from them.

What is read (``np.load``, no pickles):

* ``depth`` (N, h, w): z-depth along the optical axis, at DA3's processed resolution (by
  default the frame resized to 504 px on its long side, each side a multiple of 14);
* ``intrinsics`` (N, 3, 3): pinhole K at that processed resolution, pixels;
* ``extrinsics`` (N, 3, 4) or (N, 4, 4): world-to-camera [R | t], OpenCV axes
  (x right, y down, z forward), ``X_cam = R X_world + t``;
* ``conf`` (N, h, w), optional: per-pixel confidence (used only with ``min_conf``).

Conversions, all explicit:

* **Intrinsics to the frame size** (H, W). DA3 resizes the whole frame (no crop), possibly with
  a slightly different aspect ratio, so rows and columns scale separately by
  ``sx = W / w``, ``sy = H / h``. With pixel centres at integer coordinates, a pixel centre u
  at processed resolution covers ``[u - 0.5, u + 0.5]``, i.e. ``[(u + 0.5) sx - 0.5 ...]`` at full
  size: ``fx' = sx fx``, ``cx' = sx (cx + 0.5) - 0.5`` (and the same in y; skew scales by sx).
* **Depth to the frame size**: nearest neighbour with pixel centres aligned (depth must not be
  blended across object boundaries); the values (metres along z) do not change with resizing.
* **Units**: ``scale`` multiplies depth and camera translations (1 for metric DA3 outputs; a
  relative-depth model needs the factor that makes it metric).
* **Pointmaps**: ``X_cam(u, v) = depth(u, v) K'^-1 [u, v, 1]`` with the full-size K'. DA3 stores
  none, so they are back-projected here; pixels with depth <= 0, non-finite depth or
  confidence below ``min_conf`` become 0 (unknown).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ._frames import AdapterError, resize_nearest

__all__ = [
    "Da3Result",
    "da3_depth_at",
    "depth_to_pointmap",
    "read_da3",
    "rescale_intrinsics",
]


@dataclasses.dataclass(frozen=True)
class Da3Result:
    """DA3 outputs at the processed resolution, as stored."""

    depth: np.ndarray
    """(N, h, w) float z-depth."""
    K: np.ndarray
    """(N, 3, 3) intrinsics at (h, w)."""
    R_wc: np.ndarray
    """(N, 3, 3) world-to-camera rotation."""
    t_wc: np.ndarray
    """(N, 3) world-to-camera translation."""
    conf: np.ndarray | None
    """(N, h, w) confidence, when stored."""

    @property
    def size(self) -> tuple[int, int]:
        """Processed (h, w)."""
        return int(self.depth.shape[1]), int(self.depth.shape[2])


def read_da3(path: str | Path) -> Da3Result:
    """Read and check a DA3 ``results.npz``."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError as err:
        raise AdapterError(f"{path}: file not found") from err
    except (ValueError, OSError) as err:
        raise AdapterError(f"{path}: not a readable NPZ archive ({err})") from err
    for key in ("depth", "intrinsics", "extrinsics"):
        if key not in arrays:
            raise AdapterError(f"{path}: missing field '{key}' (have {sorted(arrays)})")
    depth = np.asarray(arrays["depth"], np.float64)
    if depth.ndim == 4 and depth.shape[-1] == 1:
        depth = depth[..., 0]
    if depth.ndim != 3:
        raise AdapterError(f"{path}: field 'depth' must be (N, H, W), got {depth.shape}")
    n = depth.shape[0]
    K = np.asarray(arrays["intrinsics"], np.float64)
    if K.shape == (3, 3):
        K = np.broadcast_to(K, (n, 3, 3)).copy()
    if K.shape != (n, 3, 3):
        raise AdapterError(f"{path}: field 'intrinsics' must be ({n}, 3, 3), got {K.shape}")
    E = np.asarray(arrays["extrinsics"], np.float64)
    if E.shape not in ((n, 3, 4), (n, 4, 4)):
        raise AdapterError(
            f"{path}: field 'extrinsics' must be ({n}, 3, 4) world-to-camera, got {E.shape}"
        )
    conf = arrays.get("conf")
    if conf is not None:
        conf = np.asarray(conf, np.float64)
        if conf.shape != depth.shape:
            raise AdapterError(f"{path}: field 'conf' must be {depth.shape}, got {conf.shape}")
    R = E[:, :3, :3]
    if np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max() > 1e-4:
        raise AdapterError(f"{path}: field 'extrinsics' rotations are not orthonormal")
    return Da3Result(depth=depth, K=K, R_wc=R.copy(), t_wc=E[:, :3, 3].copy(), conf=conf)


def rescale_intrinsics(
    K: np.ndarray, from_size: tuple[int, int], to_size: tuple[int, int]
) -> np.ndarray:
    """Intrinsics of an image resized from ``(h, w)`` to ``(H, W)`` (pixel centres at integers)."""
    (h, w), (H, W) = from_size, to_size
    sx, sy = W / w, H / h
    out = np.array(K, np.float64, copy=True)
    out[..., 0, 0] = K[..., 0, 0] * sx
    out[..., 0, 1] = K[..., 0, 1] * sx
    out[..., 0, 2] = (K[..., 0, 2] + 0.5) * sx - 0.5
    out[..., 1, 1] = K[..., 1, 1] * sy
    out[..., 1, 2] = (K[..., 1, 2] + 0.5) * sy - 0.5
    return out


def depth_to_pointmap(K: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """(…, H, W, 3) camera-frame points from z-depth (…, H, W); unknown depth (<= 0) gives 0."""
    depth = np.asarray(depth, np.float64)
    h, w = depth.shape[-2:]
    v, u = np.meshgrid(
        np.arange(h, dtype=np.float64), np.arange(w, dtype=np.float64), indexing="ij"
    )
    K = np.asarray(K, np.float64)
    fx = K[..., 0, 0][..., None, None]
    fy = K[..., 1, 1][..., None, None]
    cx = K[..., 0, 2][..., None, None]
    cy = K[..., 1, 2][..., None, None]
    s = K[..., 0, 1][..., None, None]
    y = (v - cy) / fy
    x = (u - cx - s * y) / fx
    valid = np.isfinite(depth) & (depth > 0)
    d = np.where(valid, depth, 0.0)
    return np.stack([x * d, y * d, d], axis=-1)


def da3_depth_at(
    result: Da3Result,
    frame_size: tuple[int, int],
    *,
    scale: float = 1.0,
    min_conf: float | None = None,
) -> np.ndarray:
    """(N, H, W) float64 depth at the frame size, metres (0 = unknown); see module docs."""
    depth = result.depth * float(scale)
    bad = ~np.isfinite(depth) | (depth <= 0)
    if min_conf is not None and result.conf is not None:
        bad |= result.conf < min_conf
    depth = np.where(bad, 0.0, depth)
    return np.stack([resize_nearest(d, *frame_size) for d in depth])
