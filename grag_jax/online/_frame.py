"""One time step of Stages 1–2 as the online tracker receives it, and what it lacks.

A live pipeline does not always deliver everything: the segmenter misses a frame, the depth
network lags, the hand detector loses the hand. An :class:`OnlineFrame` therefore makes every
observation optional except the camera and the upstream estimate (without those there is
nothing to pose). :func:`complete_frame` replaces each missing observation by the neutral
value that switches its terms off for that frame (an empty mask has no silhouette, no image
SoG and no mask depth; depth 0 is "unknown"; a joint of confidence 0 is ignored) and lists
what was missing, which is the frame's status.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["OBSERVATIONS", "FrameError", "OnlineFrame", "complete_frame"]

#: Optional observations of a frame, in the order a status lists them.
OBSERVATIONS = ("rgb", "object_mask", "hand_mask", "depth", "joints2d", "contact")


class FrameError(ValueError):
    """A frame that cannot be used at all (bad shapes, no camera, no upstream estimate)."""


@dataclasses.dataclass(frozen=True)
class OnlineFrame:
    """Stage 1–2 outputs of one frame (sequence-format conventions, see docs/FORMAT.md).

    Required: the camera (``K``, ``R_wc``, ``t_wc``) and the upstream estimate of this frame
    (object ``object_R``/``object_t``, hand ``hand_pose``/``hand_global_orient``/
    ``hand_transl``; the shared scales and betas are given to the tracker once). Everything
    else may be None: a missing observation switches off the terms that need it.
    ``depth`` is z-depth (H, W) in metres or a camera-frame pointmap (H, W, 3).
    """

    index: int
    K: np.ndarray
    R_wc: np.ndarray
    t_wc: np.ndarray
    object_R: np.ndarray
    object_t: np.ndarray
    hand_pose: np.ndarray
    hand_global_orient: np.ndarray
    hand_transl: np.ndarray
    rgb: np.ndarray | None = None
    object_mask: np.ndarray | None = None
    hand_mask: np.ndarray | None = None
    depth: np.ndarray | None = None
    joints2d: np.ndarray | None = None
    joints2d_conf: np.ndarray | None = None
    contact: float | None = None


_REQUIRED = {
    "K": (3, 3),
    "R_wc": (3, 3),
    "t_wc": (3,),
    "object_R": (3, 3),
    "object_t": (3,),
    "hand_pose": (45,),
    "hand_global_orient": (3,),
    "hand_transl": (3,),
}


def _required(frame: OnlineFrame, name: str) -> np.ndarray:
    value = getattr(frame, name)
    where = f"frame {frame.index}: field '{name}'"
    if value is None:
        raise FrameError(f"{where} is missing (required)")
    arr = np.asarray(value, np.float64)
    if arr.shape != _REQUIRED[name]:
        raise FrameError(f"{where} must have shape {_REQUIRED[name]}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise FrameError(f"{where} has non-finite values")
    return arr


def complete_frame(frame: OnlineFrame, height: int, width: int) -> tuple[dict, tuple[str, ...]]:
    """The frame as a dict of ``preprocess_window`` fields (leading axis 1) and what it lacks.

    Raises :class:`FrameError` (one line naming the frame and the field) for a frame that is
    unusable: a required field missing or misshapen, or an observation of the wrong size.
    """
    req = {name: _required(frame, name) for name in _REQUIRED}
    missing = []
    where = f"frame {frame.index}"

    def image(name, value, shape, dtype):
        if value is None:
            missing.append(name)
            return np.zeros(shape, dtype)
        arr = np.asarray(value)
        if arr.shape != shape:
            raise FrameError(f"{where}: field '{name}' must have shape {shape}, got {arr.shape}")
        return arr.astype(dtype, copy=False)

    rgb = image("rgb", frame.rgb, (height, width, 3), np.uint8)
    obj = image("object_mask", frame.object_mask, (height, width), bool)
    hand = image("hand_mask", frame.hand_mask, (height, width), bool)
    if frame.depth is None:
        missing.append("depth")
        depth = np.zeros((height, width), np.float32)
    else:
        d = np.asarray(frame.depth, np.float32)
        if d.shape == (height, width, 3):
            d = d[..., 2]  # a camera-frame pointmap: its z is the depth
        if d.shape != (height, width):
            raise FrameError(
                f"{where}: field 'depth' must have shape {(height, width)} (depth) or "
                f"{(height, width, 3)} (pointmap), got {np.asarray(frame.depth).shape}"
            )
        depth = np.where(np.isfinite(d) & (d > 0), d, 0.0).astype(np.float32)
    if frame.joints2d is None:
        missing.append("joints2d")
        uv, conf = np.zeros((21, 2), np.float32), np.zeros(21, np.float32)
    else:
        uv = np.asarray(frame.joints2d, np.float32)
        if uv.shape != (21, 2):
            raise FrameError(f"{where}: field 'joints2d' must have shape (21, 2), got {uv.shape}")
        conf = (
            np.ones(21, np.float32)
            if frame.joints2d_conf is None
            else np.asarray(frame.joints2d_conf, np.float32)
        )
        if conf.shape != (21,):
            raise FrameError(
                f"{where}: field 'joints2d_conf' must have shape (21,), got {conf.shape}"
            )
        # A non-finite detection is no detection.
        bad = ~np.all(np.isfinite(uv), axis=-1) | ~np.isfinite(conf)
        uv, conf = np.where(bad[:, None], 0.0, uv), np.where(bad, 0.0, conf)
    if frame.contact is None or not np.isfinite(frame.contact):
        missing.append("contact")
        contact = 0.0  # unknown contact: no contact term rather than a wrong one
    else:
        contact = float(frame.contact)
    fields = {
        "rgb": rgb[None],
        "object_mask": obj[None],
        "hand_mask": hand[None],
        "depth": depth[None],
        "K": req["K"][None],
        "R_wc": req["R_wc"][None],
        "t_wc": req["t_wc"][None],
        "joints2d": uv[None],
        "joints2d_conf": conf[None],
        "contact": np.asarray([contact], np.float32),
    }
    upstream = {k: req[k] for k in ("object_R", "object_t", "hand_pose", "hand_global_orient")}
    upstream["hand_transl"] = req["hand_transl"]
    fields["upstream"] = upstream
    order = {name: i for i, name in enumerate(OBSERVATIONS)}
    return fields, tuple(sorted(missing, key=order.__getitem__))
