"""Frames from a video file or an image folder, resampled to the sequence frame rate.

Resampling is by nearest timestamp: output frame k is at ``k / fps`` seconds and takes the
source frame whose timestamp ``i / source_fps`` is nearest (ties to the earlier frame). Output
frames continue while ``k / fps`` does not pass the last source timestamp. The correspondence
(source index and timestamp of each output frame) is returned and stored in the sequence's
``meta.json`` (``source.source_frame_indices``, ``source.frame_times``), so VLM intervals given
on the video's clock map to the right frames.

Upstream per-frame arrays (depth, hand tracks, masks) may cover either the resampled frames or
all source frames: `align_to_frames` picks by length.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

__all__ = [
    "IMAGE_SUFFIXES",
    "AdapterError",
    "FrameSource",
    "align_to_frames",
    "list_images",
    "read_frames",
    "resample_indices",
    "resize_nearest",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")


class AdapterError(ValueError):
    """Upstream data that cannot be imported; the message names the file and the field."""


@dataclasses.dataclass(frozen=True)
class FrameSource:
    """Frames selected from a video or an image folder."""

    rgb: np.ndarray
    """(N, H, W, 3) uint8 RGB of the output frames."""
    source_indices: np.ndarray
    """(N,) index of each output frame in the source."""
    frame_times: np.ndarray
    """(N,) source timestamp of each output frame, seconds."""
    source_fps: float
    """Frame rate of the source."""
    num_source_frames: int
    """Number of frames in the source."""
    fps: float
    """Frame rate of the output frames."""


def resample_indices(num_source: int, source_fps: float, fps: float) -> np.ndarray:
    """Source index of every output frame when resampling ``source_fps`` to ``fps``."""
    if num_source < 1:
        raise AdapterError("the source has no frames")
    if source_fps <= 0 or fps <= 0:
        raise AdapterError(f"frame rates must be positive, got source {source_fps}, target {fps}")
    duration = (num_source - 1) / source_fps
    count = int(np.floor(duration * fps + 1e-9)) + 1
    times = np.arange(count) / fps
    # Nearest source timestamp; ties (exactly half-way) go to the earlier frame.
    idx = np.ceil(times * source_fps - 0.5 - 1e-9).astype(np.int64)
    return np.clip(idx, 0, num_source - 1)


def list_images(folder: str | Path) -> list[Path]:
    """Image files of a folder in natural order (numbers compared as numbers)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise AdapterError(f"{folder}: not a directory of images")
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
    if not files:
        raise AdapterError(f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)})")

    def key(p: Path):
        digits = "".join(ch for ch in p.stem if ch.isdigit())
        return (int(digits) if digits else -1, p.name)

    return sorted(files, key=key)


def _read_rgb(path: Path) -> np.ndarray:
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise AdapterError(f"{path}: not a readable image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_frames(
    source: str | Path, *, fps: float = 10.0, source_fps: float | None = None
) -> FrameSource:
    """Read frames from a video file (OpenCV) or an image folder and resample them to ``fps``.

    Args:
        source: a video file, or a folder of images (sorted by the number in their names).
        fps: the output frame rate (10 in the paper).
        source_fps: frame rate of an image folder (default: ``fps``, i.e. keep every image);
            for a video it overrides the rate stored in the file.
    """
    source = Path(source)
    if source.is_dir():
        files = list_images(source)
        rate = float(source_fps if source_fps is not None else fps)
        indices = resample_indices(len(files), rate, fps)
        rgb = [_read_rgb(files[i]) for i in indices]
        num_source = len(files)
    elif source.is_file():
        rgb, indices, rate, num_source = _read_video(source, fps, source_fps)
    else:
        raise AdapterError(f"{source}: no such video file or image folder")
    shapes = {im.shape for im in rgb}
    if len(shapes) != 1:
        raise AdapterError(f"{source}: frames differ in size: {sorted(shapes)[:3]}")
    return FrameSource(
        rgb=np.stack(rgb).astype(np.uint8),
        source_indices=np.asarray(indices, np.int64),
        frame_times=np.asarray(indices, np.float64) / rate,
        source_fps=rate,
        num_source_frames=num_source,
        fps=float(fps),
    )


def _read_video(path: Path, fps: float, source_fps: float | None):
    import cv2

    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise AdapterError(f"{path}: OpenCV cannot open this video")
    try:
        rate = float(source_fps) if source_fps is not None else float(cap.get(cv2.CAP_PROP_FPS))
        if not rate > 0:
            raise AdapterError(f"{path}: the video stores no frame rate; pass source_fps")
        # Decode sequentially (seeking is unreliable across codecs) and keep what is needed;
        # the frame count in the header can be wrong, so the decoded count is authoritative.
        frames = []
        while True:
            ok, image = cap.read()
            if not ok:
                break
            frames.append(image)
    finally:
        cap.release()
    if not frames:
        raise AdapterError(f"{path}: no frame could be decoded")
    indices = resample_indices(len(frames), rate, fps)
    rgb = [cv2.cvtColor(frames[i], cv2.COLOR_BGR2RGB) for i in indices]
    return rgb, indices, rate, len(frames)


def align_to_frames(
    array: np.ndarray, frames: FrameSource, *, what: str, axis: int = 0
) -> np.ndarray:
    """Select the output frames from an upstream per-frame array.

    An array with one entry per output frame is returned as is; one with an entry per source
    frame is indexed by ``frames.source_indices``; any other length is an error naming ``what``.
    """
    n = array.shape[axis]
    n_out = len(frames.source_indices)
    if n == n_out:
        return array
    if n == frames.num_source_frames:
        return np.take(array, frames.source_indices, axis=axis)
    raise AdapterError(
        f"{what}: has {n} frames; expected {n_out} (the resampled frames) or "
        f"{frames.num_source_frames} (every source frame)"
    )


def resize_nearest(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """Nearest-neighbour resize with pixel centres aligned (no blending across edges).

    Output pixel (u, v) samples source pixel ``floor((u + 0.5) w / W)`` (and likewise for
    rows), the pixel whose area contains the output pixel's centre. Used for depth and masks,
    whose values must not be averaged.
    """
    h, w = image.shape[:2]
    if (h, w) == (height, width):
        return image
    rows = np.minimum(((np.arange(height) + 0.5) * h / height).astype(np.int64), h - 1)
    cols = np.minimum(((np.arange(width) + 0.5) * w / width).astype(np.int64), w - 1)
    return image[rows[:, None], cols[None, :]]
