"""Where online frames come from: a sequence folder replayed, or a stream folder followed.

A *sequence folder* (docs/FORMAT.md) is complete by construction (its writer renames it into
place at the end), so it is replayed frame by frame; a per-frame image that is missing or
unreadable becomes a missing observation of that frame, not an error.

A *stream folder* is what a live Stages 1–2 pipeline writes while it runs (docs/ONLINE.md):
``stream.json`` (image size, hand model and side, the shared scales and betas),
``object/gaussians.ply``, one ``frames/NNNNNN.npz`` per frame holding that frame's camera,
upstream estimate and whatever observations it has, each written atomically, and an empty
``END`` file once the last frame is written. :func:`follow_stream` yields the frames in
order as they appear.
"""

from __future__ import annotations

import dataclasses
import shutil
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..formats import (
    FormatError,
    GaussianCloud,
    atomic_path,
    frame_name,
    open_sequence,
    read_image,
    read_json,
    read_npz,
    write_gaussian_ply,
    write_json,
    write_npz,
)
from ._frame import OnlineFrame

__all__ = [
    "STREAM_FORMAT",
    "StreamInfo",
    "StreamWriter",
    "follow_stream",
    "read_stream_info",
    "sequence_frames",
    "sequence_info",
]

#: The ``format`` value of a stream folder's header (docs/ONLINE.md).
STREAM_FORMAT = "grag-jax-stream"
STREAM_FILE = "stream.json"
END_FILE = "END"
FRAMES_DIR = "frames"
ASSET_FILE = "object/gaussians.ply"

# Per-frame image folders of a sequence folder (docs/FORMAT.md, "Files"); the hand's masks
# are where `SequenceMeta.hand_mask_folder` says (one folder per hand with two hands).
_RGB_DIR, _OBJECT_DIR, _LABEL_DIR = "rgb", "masks/object", "labels"
_LABELS = {"object": 50, "right": 150, "left": 250}


@dataclasses.dataclass(frozen=True)
class StreamInfo:
    """What an online tracker needs once per stream (the rest comes with each frame)."""

    width: int
    height: int
    fps: float
    asset: Path
    hand_model: str
    hand_side: str
    hand_betas: np.ndarray
    object_scale: float
    hand_scale: float
    num_frames: int | None = None
    """Known for a replayed sequence; None for a live stream."""

    def tracker_kwargs(self) -> dict:
        """Keyword arguments of `OnlineTracker` after ``config``."""
        return dict(
            object_asset=self.asset,
            hand_model=self.hand_model,
            hand_betas=self.hand_betas,
            object_scale=self.object_scale,
            hand_scale=self.hand_scale,
            hand_side=self.hand_side,
            image_size=(self.height, self.width),
        )


# -- sequence folders -------------------------------------------------------------------------
def sequence_info(root: str | Path) -> StreamInfo:
    """The stream-level inputs of a sequence folder."""
    reader = open_sequence(root)
    init = reader.init()
    meta = reader.meta
    return StreamInfo(
        width=meta.width,
        height=meta.height,
        fps=meta.fps,
        asset=reader.gaussians_path,
        hand_model=meta.hand_model,
        hand_side=meta.hand_side,
        hand_betas=np.asarray(init.hand_betas, np.float64),
        object_scale=float(init.object_scale),
        hand_scale=float(init.hand_scale),
        num_frames=meta.num_frames,
    )


def _optional_image(path: Path, color: bool) -> np.ndarray | None:
    if not path.is_file():
        return None
    try:
        return read_image(path, color=color)
    except FormatError:
        return None


def sequence_frames(root: str | Path, start: int = 0, stop: int | None = None):
    """Replay frames ``start:stop`` of a sequence folder as `OnlineFrame`s, one at a time.

    A missing or unreadable RGB image or mask leaves that observation None (the frame's
    status says so); depth, cameras, 2D joints, contact and the initialisation come from
    the folder's arrays.
    """
    reader = open_sequence(root)
    meta, init = reader.meta, reader.init()
    stop = meta.num_frames if stop is None else min(stop, meta.num_frames)
    base = Path(root)
    for i in range(start, stop):
        rgb = _optional_image(base / _RGB_DIR / frame_name(i, meta.rgb_suffix), True)
        if meta.mask_kind == "labels":
            labels = _optional_image(base / _LABEL_DIR / frame_name(i), False)
            obj = None if labels is None else labels == _LABELS["object"]
            hand = None if labels is None else labels == _LABELS[meta.hand_side]
        else:
            obj = _optional_image(base / _OBJECT_DIR / frame_name(i), False)
            hand_dir = meta.hand_mask_folder(meta.hand_side)
            hand = _optional_image(base / hand_dir / frame_name(i), False)
            obj = None if obj is None else obj > 0
            hand = None if hand is None else hand > 0
        yield OnlineFrame(
            index=i,
            K=reader.K[i],
            R_wc=reader.R_wc[i],
            t_wc=reader.t_wc[i],
            object_R=init.object_R[i],
            object_t=init.object_t[i],
            hand_pose=init.hand_pose[i],
            hand_global_orient=init.hand_global_orient[i],
            hand_transl=init.hand_transl[i],
            rgb=rgb,
            object_mask=obj,
            hand_mask=hand,
            depth=reader.depth(i, 1)[0],
            joints2d=reader.joints2d[i],
            joints2d_conf=reader.joints2d_conf[i],
            contact=float(reader.contact[i]),
        )


# -- stream folders ---------------------------------------------------------------------------
_FRAME_ARRAYS = (
    "K",
    "R_wc",
    "t_wc",
    "object_R",
    "object_t",
    "hand_pose",
    "hand_global_orient",
    "hand_transl",
    "rgb",
    "object_mask",
    "hand_mask",
    "depth",
    "joints2d",
    "joints2d_conf",
    "contact",
)


class StreamWriter:
    """Write a stream folder frame by frame (what a live Stages 1–2 pipeline does).

    Each frame file is written atomically, so a reader never sees half a frame; `close`
    marks the end of the stream.
    """

    def __init__(self, root: str | Path, info: StreamInfo, asset: GaussianCloud | str | Path):
        self.root = Path(root)
        (self.root / FRAMES_DIR).mkdir(parents=True, exist_ok=True)
        (self.root / ASSET_FILE).parent.mkdir(parents=True, exist_ok=True)
        if isinstance(asset, GaussianCloud):
            write_gaussian_ply(self.root / ASSET_FILE, asset)
        else:
            with atomic_path(self.root / ASSET_FILE) as tmp:
                shutil.copyfile(asset, tmp)
        write_json(
            self.root / STREAM_FILE,
            {
                "format": STREAM_FORMAT,
                "version": 1,
                "width": info.width,
                "height": info.height,
                "fps": info.fps,
                "hand_model": info.hand_model,
                "hand_side": info.hand_side,
                "hand_betas": [float(b) for b in info.hand_betas],
                "object_scale": info.object_scale,
                "hand_scale": info.hand_scale,
            },
        )

    def write_frame(self, frame: OnlineFrame) -> Path:
        arrays = {
            name: np.asarray(getattr(frame, name))
            for name in _FRAME_ARRAYS
            if getattr(frame, name) is not None
        }
        path = self.root / FRAMES_DIR / frame_name(frame.index, ".npz")
        write_npz(path, arrays)
        return path

    def close(self) -> None:
        (self.root / END_FILE).touch()


def read_stream_info(root: str | Path) -> StreamInfo:
    """Read and check ``stream.json`` (errors name the file and the field)."""
    root = Path(root)
    path = root / STREAM_FILE
    data = read_json(path)
    if not isinstance(data, dict) or data.get("format") != STREAM_FORMAT:
        raise FormatError(f"{path}: field 'format' must be {STREAM_FORMAT!r}")
    if data.get("version") != 1:
        raise FormatError(f"{path}: field 'version' must be 1, got {data.get('version')!r}")
    for key in ("width", "height"):
        value = data.get(key)
        if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
            raise FormatError(f"{path}: field '{key}' must be a positive integer, got {value!r}")
    for key in ("object_scale", "hand_scale", "fps"):
        value = data.get(key)
        if not isinstance(value, int | float) or isinstance(value, bool) or not value > 0:
            raise FormatError(f"{path}: field '{key}' must be a positive number, got {value!r}")
    betas = np.asarray(data.get("hand_betas", []), np.float64)
    if betas.shape != (10,):
        raise FormatError(f"{path}: field 'hand_betas' must hold 10 numbers, got {betas.shape}")
    side = data.get("hand_side", "right")
    if side not in ("right", "left"):
        raise FormatError(f"{path}: field 'hand_side' must be 'right' or 'left', got {side!r}")
    return StreamInfo(
        width=data["width"],
        height=data["height"],
        fps=float(data["fps"]),
        asset=root / ASSET_FILE,
        hand_model=str(data.get("hand_model", "procedural")),
        hand_side=side,
        hand_betas=betas,
        object_scale=float(data["object_scale"]),
        hand_scale=float(data["hand_scale"]),
    )


def _read_frame(path: Path, index: int) -> OnlineFrame:
    arrays = read_npz(path)
    unknown = sorted(set(arrays) - set(_FRAME_ARRAYS))
    if unknown:
        raise FormatError(f"{path}: unknown field(s) {unknown}")
    fields = {name: arrays.get(name) for name in _FRAME_ARRAYS}
    if fields["contact"] is not None:
        fields["contact"] = float(np.asarray(fields["contact"]).reshape(-1)[0])
    return OnlineFrame(index=index, **fields)


def follow_stream(
    root: str | Path,
    *,
    follow: bool = True,
    poll_s: float = 0.01,
    idle_timeout_s: float = 30.0,
) -> Iterator[OnlineFrame]:
    """Yield the frames of a stream folder in order, waiting for each to appear.

    Ends when ``END`` exists and the next frame does not, or (``follow=False``) at the first
    frame not yet written. Waiting longer than ``idle_timeout_s`` for a frame raises
    `TimeoutError` naming the frame file.
    """
    root = Path(root)
    index = 0
    while True:
        path = root / FRAMES_DIR / frame_name(index, ".npz")
        waited = time.monotonic()
        while not path.is_file():
            # END is written after the last frame: with END present, a missing frame is the end.
            if not follow or ((root / END_FILE).is_file() and not path.is_file()):
                return
            if time.monotonic() - waited > idle_timeout_s:
                raise TimeoutError(
                    f"{path}: not written after {idle_timeout_s:g} s (no {END_FILE} either)"
                )
            time.sleep(poll_s)
        yield _read_frame(path, index)
        index += 1
