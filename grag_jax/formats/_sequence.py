"""Reading and writing sequence folders (format version 1), a window at a time.

`open_sequence` reads ``meta.json`` and the small per-frame tables (cameras, joints, contact,
initialisation: about 1 KB a frame); images and depth are read only for the frames a caller
asks for, and depth is memory-mapped, so peak memory is bounded by the window, not the video.
`SequenceWriter` streams frames to disk and makes the folder visible (``meta.json``) only
when every part is written.

A two-hand folder (``meta.json: hands = ["left", "right"]``, docs/FORMAT.md) is read through
the same API: a reader gives the ``hand_side`` hand's data, `SequenceReader.hand_view` the
other's; the writer takes a ``{"left": ..., "right": ...}`` mapping wherever a value belongs
to one hand.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import shutil
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from . import _layout as L
from ._io import FormatError, read_image, read_json, read_npz, write_json, write_npz, write_png
from ._layout import FrameBatch, HandObjectState, SequenceMeta

#: A value of one hand, or (two-hand folders) a mapping ``{"left": ..., "right": ...}``.
_HandArrays = np.ndarray | Mapping[str, np.ndarray]
_HandStates = HandObjectState | Mapping[str, HandObjectState]


def _meta_from_json(path: Path, data: dict) -> SequenceMeta:
    if not isinstance(data, dict):
        raise FormatError(f"{path}: expected a JSON object")
    if data.get("format") != L.FORMAT_NAME:
        raise FormatError(
            f"{path}: field 'format' must be {L.FORMAT_NAME!r}, got {data.get('format')!r}"
        )
    if data.get("version") != L.FORMAT_VERSION:
        raise FormatError(
            f"{path}: field 'version' must be {L.FORMAT_VERSION}, got {data.get('version')!r}"
        )
    fields = {f.name: f for f in dataclasses.fields(SequenceMeta)}
    unknown = sorted(set(data) - set(fields) - {"format", "version"})
    if unknown:
        raise FormatError(f"{path}: unknown field(s) {unknown}")
    kwargs = {k: v for k, v in data.items() if k in fields}
    for key in ("num_frames", "width", "height"):
        value = kwargs.get(key)
        if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
            raise FormatError(f"{path}: field '{key}' must be a positive integer, got {value!r}")
    fps = kwargs.get("fps")
    if not isinstance(fps, int | float) or isinstance(fps, bool) or not fps > 0:
        raise FormatError(f"{path}: field 'fps' must be a positive number, got {fps!r}")
    choices = {
        "hand_side": ("right", "left"),
        "depth_kind": ("depth", "pointmap"),
        "mask_kind": ("binary", "labels"),
        "rgb_suffix": (".png", ".jpg", ".jpeg"),
    }
    for key, allowed in choices.items():
        if key in kwargs and kwargs[key] not in allowed:
            raise FormatError(
                f"{path}: field '{key}' must be one of {allowed}, got {kwargs[key]!r}"
            )
    if "hands" in kwargs:
        problem = L.hands_problem(kwargs["hands"], kwargs.get("hand_side", "right"))
        if problem is not None:
            raise FormatError(f"{path}: field 'hands' {problem}")
    kwargs["fps"] = float(fps)
    return SequenceMeta(**kwargs)


def _require_hand(root: Path, meta: SequenceMeta, side: str | None) -> str:
    """``side`` (default ``meta.hand_side``) if the folder holds that hand, else FormatError."""
    side = meta.hand_side if side is None else side
    if side not in meta.tracked_hands:
        raise FormatError(
            f"{root / L.META_FILE}: field 'hands' is {list(meta.tracked_hands)}: "
            f"no {side!r} hand in this folder"
        )
    return side


def read_meta(root: str | Path) -> SequenceMeta:
    """Read and check ``meta.json`` of a sequence folder."""
    path = Path(root) / L.META_FILE
    return _meta_from_json(path, read_json(path))


def _hand_contact(path: Path, data, meta: SequenceMeta, side: str) -> tuple[object, str]:
    """Hand ``side``'s contact object in ``contact.json``'s ``data`` and its field prefix:
    the whole file in a single-hand folder, ``hands.<side>`` in a two-hand one."""
    if not meta.two_hands:
        return data, ""
    hands = data.get(L.CONTACT_HANDS_FIELD) if isinstance(data, dict) else None
    if not isinstance(hands, dict) or side not in hands:
        raise FormatError(
            f"{path}: field '{L.CONTACT_HANDS_FIELD}.{side}' missing: a two-hand folder "
            'stores {"hands": {"left": ..., "right": ...}}, each {"flags": [...]} or a VLM '
            "answer"
        )
    return hands[side], f"{L.CONTACT_HANDS_FIELD}.{side}."


def contact_flags(root: str | Path, meta: SequenceMeta, hand: str | None = None) -> np.ndarray:
    """Per-frame contact flags from ``contact.json``: explicit flags, or VLM intervals.

    ``{"flags": [0, 1, ...]}`` gives one flag per frame. A VLM answer
    ``{"contact_intervals": [{"start_sec", "end_sec"}], "no_contact_before_sec"}`` is converted
    with the sequence fps, using ``meta.source["frame_times"]`` (seconds on the original
    video's clock) when the importer recorded them. In a two-hand folder each hand has its
    own such object under ``hands.<side>``; ``hand`` picks one (default ``meta.hand_side``).
    """
    from ..stages import contact_from_intervals, parse_contact_intervals

    path = Path(root) / L.CONTACT_FILE
    side = _require_hand(Path(root), meta, hand)
    data, field = _hand_contact(path, read_json(path), meta, side)
    if isinstance(data, dict) and "flags" in data:
        flags = np.asarray(data["flags"], dtype=np.float32)
        if flags.shape != (meta.num_frames,):
            raise FormatError(
                f"{path}: field '{field}flags' must have {meta.num_frames} entries, "
                f"got {flags.shape}"
            )
        return flags
    try:
        source = f"{path}: {field[:-1]}" if field else str(path)
        intervals = parse_contact_intervals(data, source=source)
    except ValueError as err:
        raise FormatError(str(err)) from err
    times = meta.source.get("frame_times") if isinstance(meta.source, dict) else None
    if times is not None:
        return contact_from_intervals(intervals, frame_times=np.asarray(times, float))
    return contact_from_intervals(intervals, num_frames=meta.num_frames, fps=meta.fps)


class SequenceReader:
    """A sequence folder opened for reading; frames are loaded on demand.

    Use `validate_sequence` first for a full report of problems; the reader itself checks only
    what it touches, and raises `FormatError` naming the file and field.

    Everything about a hand (masks, 2D joints, contact, the initialisation's and ground
    truth's hand) is the hand ``meta.hand_side``'s; in a two-hand folder `hand_view` gives a
    reader of the other hand, whose ``meta.hand_side`` is that hand.
    """

    def __init__(self, root: str | Path):
        self.root = Path(root)
        if not self.root.is_dir():
            what = "not a folder" if self.root.exists() else "no such folder"
            raise FormatError(f"{self.root}: {what}")
        self.meta = read_meta(self.root)
        cams = read_npz(self.root / L.CAMERAS_FILE)
        self.K = np.asarray(cams["K"], np.float64)
        self.R_wc = np.asarray(cams["R_wc"], np.float64)
        self.t_wc = np.asarray(cams["t_wc"], np.float64)
        self._depth = None
        self._select(self.meta.hand_side)

    def _select(self, side: str) -> None:
        """Make hand ``side`` the reader's hand: its meta, 2D joints and contact flags."""
        self.meta = dataclasses.replace(self.meta, hand_side=side)
        joints = self._hand_arrays(L.JOINTS2D_FILE)
        try:
            self.joints2d = np.asarray(joints["uv"], np.float32)
            self.joints2d_conf = np.asarray(joints["conf"], np.float32)
        except KeyError as err:
            raise self._missing(L.JOINTS2D_FILE, err.args[0]) from None
        self.contact = contact_flags(self.root, self.meta)

    @property
    def hands(self) -> tuple[str, ...]:
        """The sides the folder holds hand data for (``("left", "right")`` with two hands)."""
        return self.meta.tracked_hands

    def hand_view(self, side: str) -> SequenceReader:
        """A reader of the same folder whose hand is ``side`` (one of `hands`).

        Its ``meta.hand_side`` is ``side``, so any single-hand consumer given the view (a
        tracker, an evaluation, a viewer) works on that hand; frames, cameras and depth are
        the same files.
        """
        side = _require_hand(self.root, self.meta, side)
        view = copy.copy(self)
        view._select(side)
        return view

    def _hand_arrays(self, name: str) -> dict[str, np.ndarray]:
        """The arrays of ``name`` for this reader's hand, under their plain names."""
        prefix = self.meta.hand_prefix(self.meta.hand_side)
        return L.select_hand_keys(read_npz(self.root / name), prefix)

    def _missing(self, name: str, key: str) -> FormatError:
        """The error for array ``key`` of this reader's hand missing from file ``name``."""
        stored = L.hand_key(key, self.meta.hand_prefix(self.meta.hand_side))
        return FormatError(f"{self.root / name}: missing array {stored!r}")

    def _state(self, name: str) -> HandObjectState:
        """The object and this reader's hand from ``init.npz`` or ``gt/gt.npz``."""
        try:
            return HandObjectState.from_arrays(self._hand_arrays(name))
        except KeyError as err:
            raise self._missing(name, err.args[0]) from None

    @property
    def num_frames(self) -> int:
        return self.meta.num_frames

    @property
    def gaussians_path(self) -> Path:
        """The object's Gaussian asset (3DGS PLY, object-local coordinates)."""
        return self.root / L.GAUSSIANS_FILE

    @property
    def mesh_path(self) -> Path | None:
        """The optional object mesh given as input."""
        return None if self.meta.object_mesh is None else self.root / self.meta.object_mesh

    @property
    def gt_mesh_path(self) -> Path | None:
        """The optional ground-truth object mesh."""
        return None if self.meta.gt_object_mesh is None else self.root / self.meta.gt_object_mesh

    def _depth_rows(self, start: int, count: int) -> np.ndarray:
        name = L.DEPTH_FILE if self.meta.depth_kind == "depth" else L.POINTMAP_FILE
        if self._depth is None:
            self._depth = _NpyRows(self.root / name)
        return self._depth.read(start, count)

    def _masks(self, index: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Frame ``index``'s object mask and the mask of each hand in `hands`."""
        name = L.frame_name(index)
        if self.meta.mask_kind == "labels":
            labels = read_image(self.root / L.LABEL_DIR / name, color=False)
            hands = {side: labels == L.HOLD_LABELS[side] for side in self.hands}
            return labels == L.HOLD_LABELS["object"], hands
        obj = read_image(self.root / L.OBJECT_MASK_DIR / name, color=False)
        hands = {
            side: read_image(self.root / self.meta.hand_mask_folder(side) / name, color=False) > 0
            for side in self.hands
        }
        return obj > 0, hands

    def depth(self, start: int, count: int) -> np.ndarray:
        """(T, H, W) float32 z-depth in metres for frames ``start:start+count`` (0 = unknown)."""
        stored = self._depth_rows(start, count).astype(np.float32, copy=False)
        depth = stored[..., 2] if self.meta.depth_kind == "pointmap" else stored
        return np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)

    def frames(self, start: int, count: int) -> FrameBatch:
        """Load ``count`` consecutive frames starting at ``start`` (clipped at the end)."""
        stop = min(start + count, self.num_frames)
        if not 0 <= start < stop:
            raise IndexError(f"frames {start}:{start + count} outside 0:{self.num_frames}")
        indices = np.arange(start, stop)
        rgb = np.stack(
            [
                read_image(
                    self.root / L.RGB_DIR / L.frame_name(i, self.meta.rgb_suffix), color=True
                )
                for i in indices
            ]
        )
        masks = [self._masks(int(i)) for i in indices]
        side = self.meta.hand_side
        others = [s for s in self.hands if s != side]
        return FrameBatch(
            indices=indices,
            rgb=rgb,
            object_mask=np.stack([m[0] for m in masks]),
            hand_mask=np.stack([m[1][side] for m in masks]),
            depth=self.depth(start, stop - start),
            K=self.K[start:stop],
            R_wc=self.R_wc[start:stop],
            t_wc=self.t_wc[start:stop],
            joints2d=self.joints2d[start:stop],
            joints2d_conf=self.joints2d_conf[start:stop],
            contact=self.contact[start:stop],
            other_hand_mask=np.stack([m[1][others[0]] for m in masks]) if others else None,
        )

    def windows(self, size: int, stride: int):
        """Iterate ``(start, FrameBatch)`` over the sliding windows that cover the sequence."""
        for start in window_starts(self.num_frames, size, stride):
            yield start, self.frames(start, size)

    def init(self) -> HandObjectState:
        """The Stage 1–2 initialisation (``init.npz``): the object and this reader's hand."""
        return self._state(L.INIT_FILE)

    def has_ground_truth(self) -> bool:
        return (self.root / L.GT_FILE).is_file()

    def ground_truth(self) -> HandObjectState | None:
        """Ground truth (``gt/gt.npz``) when the sequence has it, else None (the object and
        this reader's hand)."""
        if not self.has_ground_truth():
            return None
        return self._state(L.GT_FILE)

    def gt_hand_vertices(self, start: int = 0, count: int | None = None) -> np.ndarray | None:
        """(T, V, 3) ground-truth world vertices of this reader's hand when stored
        (memory-mapped)."""
        path = self.root / self.meta.hand_vertices_file(self.meta.hand_side)
        if not path.is_file():
            return None
        data = np.load(path, mmap_mode="r")
        stop = self.num_frames if count is None else start + count
        return np.asarray(data[start:stop])


class _NpyRows:
    """Read rows of a large ``.npy`` file with plain reads.

    A memory map would be simpler, but every page it touches stays in the process's resident
    set until the kernel needs it back; explicit reads keep resident memory at one window.
    """

    def __init__(self, path: Path):
        self.path = path
        with open(path, "rb") as handle:
            major, _ = np.lib.format.read_magic(handle)
            read_header = (
                np.lib.format.read_array_header_1_0
                if major == 1
                else np.lib.format.read_array_header_2_0
            )
            shape, fortran, dtype = read_header(handle)
            self.offset = handle.tell()
        if fortran:
            raise FormatError(f"{path}: Fortran-ordered arrays are not supported")
        self.shape, self.dtype = shape, np.dtype(dtype)
        self.row_items = int(np.prod(shape[1:], dtype=np.int64))

    def read(self, start: int, count: int) -> np.ndarray:
        count = max(0, min(count, self.shape[0] - start))
        offset = self.offset + start * self.row_items * self.dtype.itemsize
        data = np.fromfile(self.path, dtype=self.dtype, count=count * self.row_items, offset=offset)
        if data.size != count * self.row_items:
            raise FormatError(f"{self.path}: truncated (expected shape {self.shape})")
        return data.reshape((count,) + tuple(self.shape[1:]))


def window_starts(num_frames: int, size: int, stride: int) -> list[int]:
    """Starts of the sliding windows: every ``stride`` frames while a window adds a new frame.

    Consecutive windows share ``size - stride`` frames. The last window may be shorter than
    ``size`` (the tracker pads it to the static shape).
    """
    overlap = size - stride
    return list(range(0, max(num_frames - overlap, 1), stride))


def open_sequence(root: str | Path) -> SequenceReader:
    """Open a sequence folder for lazy, per-window reading."""
    return SequenceReader(root)


def _per_hand(meta: SequenceMeta, value, what: str, *, partial: bool = False) -> dict:
    """``value`` as ``{side: value}`` over the folder's hands.

    A two-hand folder takes a mapping ``{"left": ..., "right": ...}`` (``partial``: a side
    may be left out, giving None); a single-hand folder takes the value itself (or a mapping
    with the one ``hand_side`` key).
    """
    sides = meta.tracked_hands
    if isinstance(value, Mapping) and value and set(value) <= set(L.HAND_SIDES):
        values = dict(value)
    elif not meta.two_hands:
        values = {meta.hand_side: value}
    elif partial and value is None:
        values = {}
    else:
        raise ValueError(
            f"{what}: a two-hand folder takes one value per hand, "
            f"{{'left': ..., 'right': ...}}, got {type(value).__name__}"
        )
    if set(values) - set(sides) or (not partial and set(values) != set(sides)):
        raise ValueError(f"{what}: expected one value per hand {list(sides)}, got {sorted(values)}")
    return {side: values.get(side) for side in sides}


def _join_hands(meta: SequenceMeta, per_side: dict[str, dict], what: str) -> dict:
    """One NPZ's arrays from each hand's plain-named arrays: the hand keys prefixed in a
    two-hand folder (`prefix_hand_keys`), the shared (object) keys once, equal for all."""
    out: dict[str, np.ndarray] = {}
    for side, arrays in per_side.items():
        for key, value in L.prefix_hand_keys(arrays, meta.hand_prefix(side)).items():
            if key in out and not np.array_equal(out[key], value):
                raise ValueError(f"{what}: the hands disagree on the shared array {key!r}")
            out[key] = value
    return out


def _contact_object(flags, intervals, what: str) -> dict:
    """One hand's ``contact.json`` object: ``{"flags": [...]}`` or a VLM answer."""
    if (flags is None) == (intervals is None):
        raise ValueError(f"{what}give exactly one of flags or intervals")
    return intervals if intervals is not None else {"flags": [float(f) for f in flags]}


class SequenceWriter:
    """Stream a sequence to disk frame by frame; the folder appears complete or not at all.

    Everything is written into ``<root>.partial/``; `close` writes ``meta.json`` and renames
    the folder into place. Use as a context manager; on an exception the partial folder is
    removed. For a two-hand ``meta`` (``hands=("left", "right")``), every value that belongs
    to one hand (hand mask, 2D joints, contact, the hand of a state, hand vertices) is given
    as a mapping ``{"left": ..., "right": ...}``.
    """

    def __init__(self, root: str | Path, meta: SequenceMeta, *, overwrite: bool = False):
        self.root = Path(root)
        self.meta = meta
        if self.root.exists() and not overwrite:
            raise FileExistsError(f"{self.root}: already exists (pass overwrite=True)")
        self.tmp = self.root.with_name(self.root.name + ".partial")
        if self.tmp.exists():
            shutil.rmtree(self.tmp)
        self.tmp.mkdir(parents=True)
        self._written = np.zeros(meta.num_frames, bool)
        shape = (meta.num_frames, meta.height, meta.width)
        if meta.depth_kind == "pointmap":
            shape = shape + (3,)
        name = L.DEPTH_FILE if meta.depth_kind == "depth" else L.POINTMAP_FILE
        self._depth = np.lib.format.open_memmap(
            self.tmp / name, mode="w+", dtype=np.float32, shape=shape
        )

    def __enter__(self) -> SequenceWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    @property
    def path(self) -> Path:
        """Where files go until `close` (write extra files such as the asset here)."""
        return self.tmp

    def write_frame(
        self,
        index: int,
        rgb: np.ndarray,
        object_mask: np.ndarray,
        hand_mask: _HandArrays,
        depth: np.ndarray,
    ) -> None:
        """One frame: RGB uint8 (H, W, 3), boolean masks (H, W) (the hand's: one per hand in
        a two-hand folder), depth (H, W) or pointmap. A label image holds one label a pixel:
        where masks overlap, a hand's wins over the object's, the right hand's over the left's."""
        h, w = self.meta.height, self.meta.width
        hands = _per_hand(self.meta, hand_mask, "hand_mask")
        shapes = [np.shape(m) for m in (object_mask, *hands.values())]
        if rgb.shape != (h, w, 3) or any(shape != (h, w) for shape in shapes):
            raise ValueError(f"frame {index}: expected images of {h}x{w}")
        name = L.frame_name(index)
        write_png(
            self.tmp / L.RGB_DIR / L.frame_name(index, self.meta.rgb_suffix), rgb.astype(np.uint8)
        )
        if self.meta.mask_kind == "labels":
            labels = np.zeros((h, w), np.uint8)
            labels[object_mask.astype(bool)] = L.HOLD_LABELS["object"]
            for side, mask in hands.items():
                labels[np.asarray(mask, bool)] = L.HOLD_LABELS[side]
            write_png(self.tmp / L.LABEL_DIR / name, labels)
        else:
            write_png(self.tmp / L.OBJECT_MASK_DIR / name, object_mask.astype(np.uint8) * 255)
            for side, mask in hands.items():
                folder = self.meta.hand_mask_folder(side)
                write_png(self.tmp / folder / name, np.asarray(mask, bool).astype(np.uint8) * 255)
        self._depth[index] = np.asarray(depth, np.float32)
        self._written[index] = True

    def write_cameras(self, K: np.ndarray, R_wc: np.ndarray, t_wc: np.ndarray) -> None:
        write_npz(self.tmp / L.CAMERAS_FILE, {"K": K, "R_wc": R_wc, "t_wc": t_wc})

    def write_joints2d(self, uv: _HandArrays, conf: _HandArrays) -> None:
        """2D joints (N, 21, 2) and confidences (N, 21), or one of each per hand."""
        uv, conf = _per_hand(self.meta, uv, "uv"), _per_hand(self.meta, conf, "conf")
        per_side = {
            side: {
                "uv": np.asarray(uv[side], np.float32),
                "conf": np.asarray(conf[side], np.float32),
            }
            for side in self.meta.tracked_hands
        }
        write_npz(self.tmp / L.JOINTS2D_FILE, _join_hands(self.meta, per_side, "joints2d"))

    def write_contact(
        self, flags: _HandArrays | None = None, intervals: dict | None = None
    ) -> None:
        """Per-frame flags, or a VLM answer (``contact_intervals``, ``no_contact_before_sec``);
        in a two-hand folder one of the two for each hand (``{"left": ..., "right": ...}``
        mappings, a hand in either)."""
        flags = _per_hand(self.meta, flags, "flags", partial=True)
        intervals = _per_hand(self.meta, intervals, "intervals", partial=True)
        hands = {
            side: _contact_object(
                flags[side], intervals[side], f"contact of hand {side}: " * self.meta.two_hands
            )
            for side in self.meta.tracked_hands
        }
        data = {L.CONTACT_HANDS_FIELD: hands} if self.meta.two_hands else hands[self.meta.hand_side]
        write_json(self.tmp / L.CONTACT_FILE, data)

    def _write_state(self, name: str, state: _HandStates) -> None:
        states = _per_hand(self.meta, state, name)
        per_side = {side: s.to_arrays() for side, s in states.items()}
        write_npz(self.tmp / name, _join_hands(self.meta, per_side, name))

    def write_init(self, state: _HandStates) -> None:
        """The initialisation; in a two-hand folder one state per hand, sharing the object."""
        self._write_state(L.INIT_FILE, state)

    def write_ground_truth(
        self, state: _HandStates, hand_vertices: _HandArrays | None = None
    ) -> None:
        """Ground truth (one state per hand, sharing the object, in a two-hand folder) and
        optionally the true hand vertices (N, V, 3) (per hand; a hand may be left out)."""
        self._write_state(L.GT_FILE, state)
        vertices = _per_hand(self.meta, hand_vertices, "hand_vertices", partial=True)
        for side, value in vertices.items():
            if value is not None:
                path = self.tmp / self.meta.hand_vertices_file(side)
                np.save(path, np.asarray(value, np.float32))

    def write_gaussians(self, cloud) -> None:
        """The object's Gaussian asset as a 3DGS PLY (a `GaussianCloud`)."""
        from ._gaussian_ply import write_gaussian_ply

        (self.tmp / L.GAUSSIANS_FILE).parent.mkdir(parents=True, exist_ok=True)
        write_gaussian_ply(self.tmp / L.GAUSSIANS_FILE, cloud)

    def copy_file(self, source: str | Path, name: str) -> None:
        """Copy a file (e.g. a mesh or a PLY) to ``name`` inside the sequence."""
        target = self.tmp / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, target)

    def close(self) -> Path:
        """Check every frame was written, write ``meta.json``, move the folder into place."""
        missing = np.flatnonzero(~self._written)
        if missing.size:
            raise ValueError(f"{self.root}: frames never written: {missing[:10].tolist()}...")
        self._depth.flush()
        del self._depth
        write_json(self.tmp / L.META_FILE, self.meta.to_json())
        if self.root.exists():
            shutil.rmtree(self.root)
        os.replace(self.tmp, self.root)
        return self.root

    def abort(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)


def write_meta(root: str | Path, meta: SequenceMeta) -> None:
    """Rewrite ``meta.json`` of an existing folder atomically."""
    write_json(Path(root) / L.META_FILE, meta.to_json())


def write_sequence(
    root: str | Path,
    meta: SequenceMeta,
    *,
    rgb: np.ndarray,
    object_mask: np.ndarray,
    hand_mask: _HandArrays,
    depth: np.ndarray,
    K: np.ndarray,
    R_wc: np.ndarray,
    t_wc: np.ndarray,
    joints2d: _HandArrays,
    joints2d_conf: _HandArrays,
    init: _HandStates,
    gaussians,
    contact: _HandArrays | None = None,
    contact_intervals: dict | None = None,
    ground_truth: _HandStates | None = None,
    gt_hand_vertices: _HandArrays | None = None,
    files: dict[str, str | Path] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write a whole in-memory sequence (small sequences, tests); see `SequenceWriter`.

    ``files`` maps names inside the sequence (e.g. ``"object/mesh.obj"``) to files to copy.
    For a two-hand ``meta``, the hand's values (``hand_mask``, ``joints2d``,
    ``joints2d_conf``, ``init``, contact, ``ground_truth``, ``gt_hand_vertices``) are
    ``{"left": ..., "right": ...}`` mappings.
    """
    hand_masks = _per_hand(meta, hand_mask, "hand_mask")
    with SequenceWriter(root, meta, overwrite=overwrite) as writer:
        for i in range(meta.num_frames):
            hands = {side: masks[i] for side, masks in hand_masks.items()}
            writer.write_frame(i, rgb[i], object_mask[i], hands, depth[i])
        writer.write_cameras(K, R_wc, t_wc)
        writer.write_joints2d(joints2d, joints2d_conf)
        writer.write_contact(flags=contact, intervals=contact_intervals)
        writer.write_init(init)
        writer.write_gaussians(gaussians)
        if ground_truth is not None:
            writer.write_ground_truth(ground_truth, gt_hand_vertices)
        for name, source in (files or {}).items():
            writer.copy_file(source, name)
    return Path(root)
