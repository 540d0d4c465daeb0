"""Per-frame hand-object contact flags c_t: from a VLM's time intervals, or from the masks.

Two sources, as in the paper:

* **VLM intervals** (the preferred source). The model is asked for a JSON object
  ``{"contact_intervals": [{"start_sec": s, "end_sec": e}, ...], "no_contact_before_sec": b}``;
  frame t with timestamp tau_t (seconds) is in contact when ``s <= tau_t <= e`` for some interval
  (both ends inclusive) and ``tau_t >= b``. Timestamps are ``t / fps`` unless the sequence
  recorded the source timestamps of its frames (after fps resampling), which are then used so
  that the VLM's clock (the original video) and the frames agree.
* **Per hand** (two hands): ``{"left": A, "right": A}``, each ``A`` the single-hand answer
  above (`parse_hand_contact_intervals`).
* **Mask proximity** (the model-free fallback): dilate the binary hand and object masks with a
  ``k x k`` max-pool (stride 1, k = 3 in the paper), contact where the dilated masks overlap.
  Two masks overlap after a k x k dilation of both exactly when some hand pixel and some object
  pixel are within ``k - 1`` pixels of each other in the Chebyshev metric.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

__all__ = [
    "ContactIntervals",
    "ContactIntervalsError",
    "binary_scores",
    "contact_from_intervals",
    "contact_from_masks",
    "dilate_mask",
    "load_contact_intervals",
    "load_hand_contact_intervals",
    "parse_contact_intervals",
    "parse_hand_contact_intervals",
]


class ContactIntervalsError(ValueError):
    """A VLM contact answer that does not follow the expected schema."""


class ContactIntervals:
    """Parsed VLM answer: closed intervals in seconds and the no-contact-before bound.

    Attributes:
        intervals: tuple of ``(start_sec, end_sec)`` with ``0 <= start <= end``.
        no_contact_before_sec: frames earlier than this are never in contact (0 when absent).
    """

    __slots__ = ("intervals", "no_contact_before_sec")

    def __init__(
        self, intervals: Sequence[tuple[float, float]], no_contact_before_sec: float = 0.0
    ):
        self.intervals = tuple((float(s), float(e)) for s, e in intervals)
        self.no_contact_before_sec = float(no_contact_before_sec)

    def __repr__(self) -> str:
        return (
            f"ContactIntervals(intervals={list(self.intervals)}, "
            f"no_contact_before_sec={self.no_contact_before_sec})"
        )

    def to_dict(self) -> dict[str, Any]:
        """The JSON object in the prompt's schema."""
        return {
            "contact_intervals": [{"start_sec": s, "end_sec": e} for s, e in self.intervals],
            "no_contact_before_sec": self.no_contact_before_sec,
        }


_JSON_BLOCK = re.compile(r"```(?:json)?\s*(\{.*?\})\s*```", re.DOTALL)


def _number(value: Any, where: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ContactIntervalsError(f"{source}: {where} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value < 0.0:
        raise ContactIntervalsError(f"{source}: {where} must be finite and >= 0, got {value}")
    return value


def _answer_object(answer: str | Mapping[str, Any], source: str) -> Mapping[str, Any]:
    """The JSON object of a VLM answer: a dict as is, JSON text or a fenced ```json block."""
    if isinstance(answer, str):
        match = _JSON_BLOCK.search(answer)
        text = match.group(1) if match else answer.strip()
        try:
            answer = json.loads(text)
        except json.JSONDecodeError as err:
            raise ContactIntervalsError(f"{source}: not valid JSON ({err})") from err
    if not isinstance(answer, Mapping):
        raise ContactIntervalsError(f"{source}: expected a JSON object, got {type(answer)}")
    return answer


def parse_contact_intervals(
    answer: str | Mapping[str, Any], *, source: str = "<contact answer>"
) -> ContactIntervals:
    """Parse a VLM answer (dict, JSON text, or text with a fenced ```json block).

    ``contact_intervals`` is required (an empty list means no contact);
    ``no_contact_before_sec`` is optional (0); ``timeline_reasoning`` and any other key are
    ignored. Raises `ContactIntervalsError` naming ``source`` and the offending field.
    """
    answer = _answer_object(answer, source)
    if "contact_intervals" not in answer:
        raise ContactIntervalsError(f"{source}: missing field 'contact_intervals'")
    raw = answer["contact_intervals"]
    if not isinstance(raw, list):
        raise ContactIntervalsError(f"{source}: 'contact_intervals' must be a list")
    intervals = []
    for i, item in enumerate(raw):
        if not isinstance(item, Mapping) or "start_sec" not in item or "end_sec" not in item:
            raise ContactIntervalsError(
                f"{source}: contact_intervals[{i}] must be an object with start_sec and end_sec"
            )
        start = _number(item["start_sec"], f"contact_intervals[{i}].start_sec", source)
        end = _number(item["end_sec"], f"contact_intervals[{i}].end_sec", source)
        if end < start:
            raise ContactIntervalsError(
                f"{source}: contact_intervals[{i}] ends ({end}) before it starts ({start})"
            )
        intervals.append((start, end))
    before = answer.get("no_contact_before_sec", 0.0)
    before = 0.0 if before is None else _number(before, "no_contact_before_sec", source)
    return ContactIntervals(intervals, before)


def parse_hand_contact_intervals(
    answer: str | Mapping[str, Any],
    *,
    hands: Sequence[str] = ("left", "right"),
    source: str = "<contact answer>",
) -> dict[str, ContactIntervals]:
    """Parse a per-hand VLM answer ``{"left": A, "right": A}``: ``{side: ContactIntervals}``.

    Each ``A`` is a single-hand answer (``contact_intervals``, ``no_contact_before_sec``), so
    the VLM is asked the single-hand question once per hand and the answers are put side by
    side; the whole may be JSON text or a fenced ```json block, as for one hand. Every side of
    ``hands`` is required; a single-hand answer is refused (it does not say which hand).
    Errors name ``source`` and the hand (``vlm.json [left]: contact_intervals[0] ...``).
    """
    answer = _answer_object(answer, source)
    if "contact_intervals" in answer:
        raise ContactIntervalsError(
            f"{source}: a single-hand answer (field 'contact_intervals'); two hands need "
            '{"left": {"contact_intervals": ...}, "right": {...}}'
        )
    for side in hands:
        if side not in answer:
            raise ContactIntervalsError(
                f"{source}: missing field '{side}' (a per-hand answer is "
                '{"left": {"contact_intervals": ...}, "right": {...}})'
            )
    return {
        side: parse_contact_intervals(answer[side], source=f"{source} [{side}]") for side in hands
    }


def _read_answer(path: str | Path) -> tuple[str, str]:
    """(text, source name) of a VLM answer file."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8"), str(path)
    except OSError as err:
        raise ContactIntervalsError(f"{path}: cannot read contact intervals ({err})") from err


def load_contact_intervals(path: str | Path) -> ContactIntervals:
    """Read a VLM answer from a ``.json`` file (or a text file holding a fenced json block)."""
    text, source = _read_answer(path)
    return parse_contact_intervals(text, source=source)


def load_hand_contact_intervals(
    path: str | Path, *, hands: Sequence[str] = ("left", "right")
) -> dict[str, ContactIntervals]:
    """Read a per-hand VLM answer from a file (see `parse_hand_contact_intervals`)."""
    text, source = _read_answer(path)
    return parse_hand_contact_intervals(text, hands=hands, source=source)


def contact_from_intervals(
    intervals: ContactIntervals | Mapping[str, Any] | str,
    *,
    num_frames: int | None = None,
    fps: float = 10.0,
    frame_times: ArrayLike | None = None,
) -> Float[np.ndarray, " frames"]:
    """Per-frame flags (float 0/1) from VLM intervals.

    Args:
        intervals: a `ContactIntervals`, or anything `parse_contact_intervals` accepts.
        num_frames: number of frames; timestamps are then ``t / fps``.
        fps: the sequence frame rate (ignored when ``frame_times`` is given).
        frame_times: seconds of each frame on the VLM's clock (the source video), e.g. the
            timestamps recorded when the video was resampled; overrides ``num_frames``/``fps``.
    """
    if not isinstance(intervals, ContactIntervals):
        intervals = parse_contact_intervals(intervals)
    if frame_times is None:
        if num_frames is None:
            raise ValueError("contact_from_intervals needs num_frames or frame_times")
        if fps <= 0:
            raise ValueError(f"fps must be positive, got {fps}")
        times = np.arange(num_frames, dtype=np.float64) / float(fps)
    else:
        times = np.asarray(frame_times, dtype=np.float64).reshape(-1)
    # A frame exactly on an interval end is inside; a relative tolerance absorbs t / fps
    # round-off (e.g. 0.7 != 7 / 10 in binary floating point).
    tol = 1e-9 * max(1.0, float(np.max(np.abs(times))) if times.size else 1.0)
    flags = np.zeros(times.shape, dtype=bool)
    for start, end in intervals.intervals:
        flags |= (times >= start - tol) & (times <= end + tol)
    flags &= times >= intervals.no_contact_before_sec - tol
    return flags.astype(np.float32)


def dilate_mask(
    mask: Bool[ArrayLike, "*batch H W"], kernel_size: int = 3
) -> Bool[Array, "*batch H W"]:
    """Binary dilation by a ``kernel_size x kernel_size`` max-pool with stride 1 ('same' size).

    Pixels outside the image count as background (the pool is padded with zeros).
    """
    if kernel_size < 1 or kernel_size % 2 == 0:
        raise ValueError(f"kernel_size must be a positive odd integer, got {kernel_size}")
    mask = jnp.asarray(mask)
    if kernel_size == 1:
        return mask.astype(bool)
    x = mask.astype(jnp.int8)
    window = (1,) * (x.ndim - 2) + (kernel_size, kernel_size)
    half = kernel_size // 2
    padding = [(0, 0)] * (x.ndim - 2) + [(half, half), (half, half)]
    pooled = jax.lax.reduce_window(
        x, jnp.array(0, jnp.int8), jax.lax.max, window, (1,) * x.ndim, padding
    )
    return pooled > 0


def contact_from_masks(
    hand_mask: Bool[ArrayLike, "*batch H W"],
    object_mask: Bool[ArrayLike, "*batch H W"],
    *,
    kernel_size: int = 3,
    min_overlap_pixels: int = 1,
) -> Float[Array, "*batch"]:
    """Mask-proximity contact: 1 where the dilated hand and object masks share a pixel.

    Args:
        hand_mask, object_mask: boolean masks, ``[..., H, W]`` (e.g. ``[T, H, W]``).
        kernel_size: side of the square max-pool used to dilate both masks (3 in the paper;
            larger values flag contact from further apart).
        min_overlap_pixels: overlapping pixels required for a contact (1 = any overlap).
    """
    hand = dilate_mask(hand_mask, kernel_size)
    obj = dilate_mask(object_mask, kernel_size)
    overlap = jnp.sum(hand & obj, axis=(-2, -1))
    return (overlap >= min_overlap_pixels).astype(jnp.float32)


def filter_contact(flags: ArrayLike, width: int) -> np.ndarray:
    """Per-frame contact flags with short flickers removed: a running median.

    A grasp starts and ends once per contact, and it lasts many frames; a per-frame
    classifier (a VLM asked frame by frame, the mask-proximity fallback under a mask error)
    flickers around that, and an isolated wrong flag pulls the hand onto the object in a
    frame where it does not touch it (or lets it float in one where it does). The median over
    ``width`` frames (odd; 1 leaves the flags as given) removes every run shorter than
    ``(width + 1) / 2`` frames that has frames on both sides.

    At the ends a short run is seen from one side only, and the two errors do not cost the
    same: a false contact pulls a hand that may be centimetres away onto the object, a missed
    one only drops the attraction for a frame that the other terms still place. The ends are
    mirrored (the end frame not repeated, so the first frame is judged by the frames after
    it), and there the median may remove contact but never add it: a one-frame contact at an
    end is removed, a release at the last frame (or a grasp that starts at the second) stays
    as given. Exact flags of a grasp therefore come out as they went in unless the grasp
    lasts one frame at an end. A host function on the whole sequence's flags (one float per
    frame).
    """
    flags = np.asarray(flags, dtype=np.float32).reshape(-1)
    if width < 1 or width % 2 == 0:
        raise ValueError(f"the contact filter width must be odd and positive, got {width}")
    half = min(width // 2, flags.size - 1)
    if half <= 0:
        return flags.copy()
    padded = np.pad(flags, half, mode="reflect")  # mirrored, the end frame not repeated
    median = np.median(np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1), -1)
    # Where the window reaches past an end, the median may remove contact, never add it.
    ends = np.zeros(flags.size, bool)
    ends[:half] = ends[-half:] = True
    return np.where(ends, np.minimum(median, flags), median).astype(np.float32)


def binary_scores(prediction: ArrayLike, target: ArrayLike) -> dict[str, float]:
    """Scores of binary per-frame predictions against ground truth (positive = contact).

    Returns precision, recall, F1, accuracy and balanced accuracy (mean of the in-contact and
    no-contact class recalls), plus the confusion counts. A class absent from ``target``
    contributes nothing to the balanced accuracy (it averages the classes present); undefined
    precision/recall/F1 (no predicted or no true positives) are reported as 0.
    """
    pred = np.asarray(prediction).reshape(-1) > 0.5
    gt = np.asarray(target).reshape(-1) > 0.5
    if pred.shape != gt.shape:
        raise ValueError(f"prediction has {pred.size} frames, target has {gt.size}")
    tp = int(np.sum(pred & gt))
    tn = int(np.sum(~pred & ~gt))
    fp = int(np.sum(pred & ~gt))
    fn = int(np.sum(~pred & gt))
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    class_recalls = []
    if tp + fn:
        class_recalls.append(recall)
    if tn + fp:
        class_recalls.append(tn / (tn + fp))
    balanced = float(np.mean(class_recalls)) if class_recalls else 0.0
    total = max(1, pred.size)
    return {
        "precision": precision,
        "recall": recall,
        "f1": f1,
        "accuracy": (tp + tn) / total,
        "balanced_accuracy": balanced,
        "tp": tp,
        "tn": tn,
        "fp": fp,
        "fn": fn,
    }
