"""Validation of a sequence folder before any compute: every problem, each named precisely.

`validate_sequence` never raises on bad data; it returns one `Problem` per thing that is
wrong (missing file, wrong shape or dtype, frame counts that disagree, non-finite values,
masks that are not binary, an invalid intrinsic matrix, a rotation that is not a rotation,
a Gaussian asset the tracker cannot use), each naming the file and the field. It refuses
what the tracker would trip on, so a sequence that validates never crashes ``track``.
`check_sequence` also returns *warnings*: inputs that are well formed but carry no usable
signal (no object or hand pixels in any frame, contact intervals outside the video, no
detected joint, no depth), which ``validate`` and ``track`` print. Images are read one at a
time and depth is memory-mapped, so validating a long video does not hold it in memory.
Anything that is not a regular file (a named pipe, a device) is refused without opening it.
A two-hand folder (``meta.json: hands``) is checked hand by hand: each hand's mask folder
or label, prefixed arrays and contact, with a warning per hand that has no pixels.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from . import _layout as L
from ._io import FormatError, read_image, read_json, read_npz
from ._layout import SequenceMeta


@dataclasses.dataclass(frozen=True)
class Problem:
    """One thing wrong with a sequence folder."""

    file: str
    """Path relative to the sequence root."""
    field: str
    """Field (array key, JSON key, frame) within the file, or "" for the file itself."""
    message: str
    """What was found and what was expected."""

    def __str__(self) -> str:
        where = f"{self.file}: {self.field}" if self.field else self.file
        return f"{where}: {self.message}" if where else self.message


@dataclasses.dataclass(frozen=True)
class SequenceReport:
    """What `check_sequence` found: problems (the folder is invalid) and warnings."""

    problems: list[Problem]
    warnings: list[Problem]


class SequenceInvalidError(ValueError):
    """Raised by `require_valid`: the message lists every problem."""

    def __init__(self, root: Path, problems: list[Problem]):
        self.problems = problems
        lines = "\n".join(f"  - {p}" for p in problems)
        super().__init__(f"{root}: {len(problems)} problem(s) in the sequence:\n{lines}")


_ROTATION_TOLERANCE = 1e-4

#: Fewest Gaussians the tracker can use: the object's shape (its signed distance) is built
#: from the Gaussian centres and needs at least a tetrahedron's worth.
MIN_GAUSSIANS = 4
#: Physical range of a Gaussian's linear scale (metres): below it the splat is numerically a
#: point (1/sigma^2 overflows float32 in the objective), above it larger than any hand-held
#: object. The file stores log scales, so this is log-scale in [-16.1, 2.3].
SCALE_RANGE_M = (1e-7, 10.0)
#: Range of the stored opacity logit: beyond it float32 saturates the sigmoid, and values far
#: outside usually mean the file stores something else (a byte 0..255, not a logit).
OPACITY_LOGIT_RANGE = (-30.0, 30.0)


class _Collector:
    def __init__(self, root: Path):
        self.root = root
        self.problems: list[Problem] = []
        self.warnings: list[Problem] = []

    def add(self, file: str, field: str, message: str) -> None:
        self.problems.append(Problem(file, field, message))

    def warn(self, file: str, field: str, message: str) -> None:
        self.warnings.append(Problem(file, field, message))

    def regular(self, name: str, required: bool = True) -> bool:
        """Whether ``name`` is a regular file; reports it missing (or not a file) otherwise."""
        path = self.root / name
        if path.is_file():
            return True
        if path.exists() or path.is_symlink():
            what = "a folder" if path.is_dir() else "not a regular file (a named pipe or device?)"
            self.add(name, "", f"{what}, expected a file")
        elif required:
            self.add(name, "", "missing file")
        return False

    def npz(self, name: str, required: bool = True) -> dict[str, np.ndarray] | None:
        path = self.root / name
        if not self.regular(name, required):
            return None
        try:
            return read_npz(path)
        except FormatError as err:
            self.add(name, "", str(err).split(": ", 1)[-1])
            return None

    def array(
        self, name: str, arrays: dict, key: str, shape: tuple, *, kind: str = "f"
    ) -> np.ndarray | None:
        """Check presence, dtype kind, shape (None = any) and finiteness of one array."""
        if key not in arrays:
            self.add(name, key, f"missing array (expected shape {_shape_text(shape)})")
            return None
        value = arrays[key]
        if value.dtype.kind not in ("f" if kind == "f" else "iuf" if kind == "n" else kind):
            self.add(name, key, f"expected a floating-point array, got dtype {value.dtype}")
            return None
        if value.dtype.kind == "f" and value.dtype.itemsize < 4:
            self.add(name, key, f"expected float32 or float64, got {value.dtype} (too coarse)")
            return None
        if len(value.shape) != len(shape) or any(
            e is not None and e != a for e, a in zip(shape, value.shape, strict=False)
        ):
            self.add(name, key, f"expected shape {_shape_text(shape)}, got {value.shape}")
            return None
        bad = ~np.isfinite(value)
        if bad.any():
            where = np.argwhere(bad)[0].tolist()
            self.add(name, key, f"{int(bad.sum())} non-finite value(s), first at index {where}")
            return None
        return value


def _shape_text(shape: tuple) -> str:
    return "(" + ", ".join("?" if s is None else str(s) for s in shape) + ")"


def _check_rotations(c: _Collector, name: str, key: str, rotations: np.ndarray) -> None:
    eye = np.eye(3)
    ortho = np.abs(rotations @ np.swapaxes(rotations, -1, -2) - eye).max(axis=(-2, -1))
    det = np.linalg.det(rotations)
    bad = np.flatnonzero((ortho > _ROTATION_TOLERANCE) | (np.abs(det - 1.0) > _ROTATION_TOLERANCE))
    if bad.size:
        c.add(
            name,
            key,
            f"{bad.size} matri(ces) are not rotations (R R^T = I, det R = +1), first frame "
            f"{int(bad[0])} (max |R R^T - I| {float(ortho[bad[0]]):.2e}, "
            f"det {float(det[bad[0]]):.4f})",
        )


def _check_intrinsics(c: _Collector, K: np.ndarray, meta: SequenceMeta) -> None:
    fx, fy = K[:, 0, 0], K[:, 1, 1]
    bottom_ok = np.all(np.abs(K[:, 2] - np.array([0.0, 0.0, 1.0])) < 1e-9, axis=1)
    lower_ok = np.abs(K[:, 1, 0]) < 1e-9
    focal_ok = (fx > 0) & (fy > 0)
    cx, cy = K[:, 0, 2], K[:, 1, 2]
    centre_ok = (
        (cx > -meta.width) & (cx < 2 * meta.width) & (cy > -meta.height) & (cy < 2 * meta.height)
    )
    bad = np.flatnonzero(~(bottom_ok & lower_ok & focal_ok & centre_ok))
    if bad.size:
        c.add(
            L.CAMERAS_FILE,
            "K",
            f"{bad.size} invalid intrinsic matri(ces), first frame {int(bad[0])}: expected "
            "[[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0 and the principal point "
            f"near the {meta.width}x{meta.height} image",
        )


def _check_positive(c: _Collector, name: str, arrays: dict, key: str) -> None:
    value = c.array(name, arrays, key, ())
    if value is not None and not float(value) > 0:
        c.add(name, key, f"must be positive, got {float(value)}")


def _warn_unprefixed(c: _Collector, name: str, arrays: dict, meta: SequenceMeta) -> None:
    """In a two-hand folder, a hand's array under its single-hand name is never read."""
    if not meta.two_hands:
        return
    for key in L.PER_HAND_KEYS:
        if key in arrays:
            stored = " and ".join(repr(L.hand_key(key, side)) for side in meta.tracked_hands)
            c.warn(name, key, f"ignored in a two-hand folder: each hand's array is {stored}")


def _check_state(
    c: _Collector, name: str, arrays: dict, meta: SequenceMeta, ground_truth: bool
) -> None:
    """The object's arrays, then each hand's (prefixed in a two-hand folder)."""
    n = meta.num_frames
    rot = c.array(name, arrays, "object_R", (n, 3, 3))
    if rot is not None:
        _check_rotations(c, name, "object_R", rot)
    c.array(name, arrays, "object_t", (n, 3))
    _check_positive(c, name, arrays, "object_scale")
    for side in meta.tracked_hands:
        prefix = meta.hand_prefix(side)
        _check_positive(c, name, arrays, L.hand_key("hand_scale", prefix))
        shapes = {
            "hand_pose": (n, L.NUM_ARTICULATION),
            "hand_global_orient": (n, 3),
            "hand_transl": (n, 3),
            "hand_betas": (L.NUM_BETAS,),
        }
        for key, shape in shapes.items():
            c.array(name, arrays, L.hand_key(key, prefix), shape)
        optional = {"joints3d": (n, L.NUM_JOINTS, 3), "contact": (n,)} if ground_truth else {}
        for key, shape in optional.items():
            if L.hand_key(key, prefix) in arrays:
                c.array(name, arrays, L.hand_key(key, prefix), shape)
    _warn_unprefixed(c, name, arrays, meta)


def _check_gt_hand_vertices(c: _Collector, meta: SequenceMeta) -> None:
    """Each hand's optional vertex file: a float32/64 (N, V, 3) array."""
    for side in meta.tracked_hands:
        name = meta.hand_vertices_file(side)
        if not c.regular(name, required=False):
            continue
        try:
            data = np.load(c.root / name, mmap_mode="r")
        except (ValueError, OSError) as err:
            c.add(name, "", f"not a readable .npy array ({err})")
            continue
        if data.ndim != 3 or data.shape[0] != meta.num_frames or data.shape[2] != 3:
            c.add(name, "", f"expected shape ({meta.num_frames}, V, 3), got {data.shape}")
        elif data.dtype.kind != "f" or data.dtype.itemsize < 4:
            c.add(name, "", f"expected float32 metres, got dtype {data.dtype}")
    if meta.two_hands and (c.root / L.GT_HAND_VERTICES_FILE).exists():
        stored = " and ".join(meta.hand_vertices_file(side) for side in meta.tracked_hands)
        c.warn(
            L.GT_HAND_VERTICES_FILE, "", f"ignored in a two-hand folder: each hand's is {stored}"
        )


def _mask_parts(meta: SequenceMeta) -> dict[str, tuple[str, int]]:
    """Each segmented part's binary mask folder and HOLD label: the object and the hand
    (``"hand"``), or each hand (``"left hand"``, ``"right hand"``) in a two-hand folder."""
    parts = {"object": (L.OBJECT_MASK_DIR, L.HOLD_LABELS["object"])}
    for side in meta.tracked_hands:
        part = f"{side} hand" if meta.two_hands else "hand"
        parts[part] = (meta.hand_mask_folder(side), L.HOLD_LABELS[side])
    return parts


def _check_images(c: _Collector, meta: SequenceMeta) -> None:
    h, w = meta.height, meta.width
    parts = _mask_parts(meta)
    part_of = {folder: part for part, (folder, _) in parts.items()}
    if meta.mask_kind == "labels":
        folders = [(L.LABEL_DIR, "labels")]
    else:
        folders = [(folder, "mask") for folder in part_of]
    allowed_labels = np.array(sorted(L.HOLD_LABELS.values()))
    checks = [(L.RGB_DIR, "rgb")] + folders
    # Pixels of each mask over all frames (for the "no usable signal" warnings).
    pixels = dict.fromkeys(parts, 0)
    readable = dict.fromkeys(parts, 0)
    for folder, kind in checks:
        if not (c.root / folder).is_dir():
            c.add(folder + "/", "", f"missing folder (expected {meta.num_frames} frames)")
            continue
        suffix = meta.rgb_suffix if kind == "rgb" else ".png"
        missing = []
        for i in range(meta.num_frames):
            name = f"{folder}/{L.frame_name(i, suffix)}"
            path = c.root / name
            if not path.is_file():
                if path.exists():
                    c.regular(name)
                else:
                    missing.append(i)
                continue
            try:
                image = read_image(path, color=None)
            except FormatError:
                c.add(name, "", "not a readable image")
                continue
            expected = (h, w, 3) if kind == "rgb" else (h, w)
            shape = image.shape
            if kind == "rgb" and image.ndim == 2:
                shape = (*image.shape, 1)
            if shape != expected:
                c.add(
                    name,
                    "",
                    f"expected an image of shape {expected}, got {image.shape}",
                )
                continue
            if image.dtype != np.uint8:
                c.add(name, "", f"expected 8-bit pixels, got {image.dtype}")
                continue
            if kind == "mask":
                part = part_of[folder]
                pixels[part] += int(np.count_nonzero(image))
                readable[part] += 1
                values = np.unique(image)
                if not (np.isin(values, [0, 255]).all() or np.isin(values, [0, 1]).all()):
                    c.add(
                        name,
                        "",
                        f"mask is not binary: values {values[:8].tolist()} (expected 0 and 255)",
                    )
            elif kind == "labels":
                for part, (_, label) in parts.items():
                    pixels[part] += int(np.count_nonzero(image == label))
                    readable[part] += 1
                values = np.unique(image)
                extra = values[~np.isin(values, allowed_labels)]
                if extra.size:
                    c.add(
                        name,
                        "",
                        f"label values {extra[:8].tolist()} are not HOLD's "
                        f"{allowed_labels.tolist()}",
                    )
        if missing:
            c.add(
                folder + "/",
                "",
                f"{len(missing)} missing frame(s), first {L.frame_name(missing[0], suffix)}",
            )
        extra = sorted(
            p.name
            for p in (c.root / folder).iterdir()
            if p.is_file()
            and p.suffix == suffix
            and p.stem.isdigit()
            and int(p.stem) >= meta.num_frames
        )
        if extra:
            c.add(
                folder + "/",
                "",
                f"{len(extra)} frame(s) beyond num_frames={meta.num_frames}, first {extra[0]}",
            )
    where = L.LABEL_DIR + "/" if meta.mask_kind == "labels" else None
    for part, (folder, _) in parts.items():
        if readable[part] == meta.num_frames and pixels[part] == 0:
            c.warn(
                where or folder + "/",
                "",
                f"no {part} pixels in any frame: the {part} silhouette and colour terms have "
                "nothing to fit (check the segmentation)",
            )


def _check_depth(c: _Collector, meta: SequenceMeta) -> None:
    name = L.DEPTH_FILE if meta.depth_kind == "depth" else L.POINTMAP_FILE
    path = c.root / name
    if not c.regular(name):
        return
    try:
        data = np.load(path, mmap_mode="r")
    except (ValueError, OSError) as err:
        c.add(name, "", f"not a readable .npy array ({err})")
        return
    expected = (meta.num_frames, meta.height, meta.width) + (
        (3,) if meta.depth_kind == "pointmap" else ()
    )
    if data.shape != expected:
        c.add(name, "", f"expected shape {expected}, got {data.shape}")
        return
    if data.dtype.kind != "f" or data.dtype.itemsize < 4:
        c.add(name, "", f"expected float32 metres, got dtype {data.dtype}")
        return
    nonfinite = negative = positive = 0
    first = None
    for start in range(0, meta.num_frames, 16):
        chunk = np.asarray(data[start : start + 16])
        bad = ~np.isfinite(chunk)
        nonfinite += int(bad.sum())
        z = chunk[..., 2] if meta.depth_kind == "pointmap" else chunk
        negative += int((np.nan_to_num(z) < 0).sum())
        positive += int((np.nan_to_num(z) > 0).sum())
        if first is None and bad.any():
            first = start + int(np.argwhere(bad)[0][0])
    if nonfinite:
        c.add(
            name,
            "",
            f"{nonfinite} non-finite value(s), first in frame {first} (store 0 for unknown depth)",
        )
    if negative:
        c.add(name, "", f"{negative} negative depth value(s) (expected z >= 0 metres)")
    if not nonfinite and not positive:
        c.warn(name, "", "no known depth in any frame (all 0): the depth term has nothing to fit")


def _check_contact(c: _Collector, meta: SequenceMeta) -> None:
    """Each hand's contact (the file, or ``hands.<side>`` in a two-hand folder)."""
    if not c.regular(L.CONTACT_FILE):
        return
    path = c.root / L.CONTACT_FILE
    try:
        data = read_json(path)
    except FormatError as err:
        c.add(L.CONTACT_FILE, "", str(err).split(": ", 1)[-1])
        return
    hands = data.get(L.CONTACT_HANDS_FIELD) if isinstance(data, dict) else None
    if meta.two_hands and isinstance(hands, dict):
        unknown = sorted(set(hands) - set(meta.tracked_hands), key=str)
        if unknown:
            c.add(
                L.CONTACT_FILE,
                L.CONTACT_HANDS_FIELD,
                f"unknown hand(s) {unknown} (expected {list(meta.tracked_hands)})",
            )
    for side in meta.tracked_hands:
        _check_hand_contact(c, meta, path, data, side)


def _check_hand_contact(c: _Collector, meta: SequenceMeta, path: Path, data, side: str) -> None:
    """One hand's contact object: N flags of 0/1, or intervals that put a frame in contact."""
    from ._sequence import _hand_contact, contact_flags

    try:
        own, field = _hand_contact(path, data, meta, side)
        flags = contact_flags(c.root, meta, hand=side)
    except (FormatError, ValueError, TypeError) as err:
        c.add(L.CONTACT_FILE, "", str(err).split(": ", 1)[-1])
        return
    if isinstance(own, dict) and "flags" in own and not np.isin(flags, [0.0, 1.0]).all():
        c.add(L.CONTACT_FILE, f"{field}flags", "expected 0 or 1 for every frame")
    intervals = own.get("contact_intervals") if isinstance(own, dict) else None
    if intervals and not np.any(flags):
        c.warn(
            L.CONTACT_FILE,
            f"{field}contact_intervals",
            f"{len(intervals)} interval(s), none inside the video "
            f"(0 to {meta.num_frames / meta.fps:.2f} s at {meta.fps:g} fps): no frame is in "
            "contact (are the times in seconds of this video?)",
        )


def _check_gaussians(c: _Collector) -> None:
    """The asset: a readable 3DGS PLY that the tracker can use (count, scales, opacities)."""
    from ._gaussian_ply import _vertex_table, read_gaussian_ply

    name = L.GAUSSIANS_FILE
    path = c.root / name
    if not path.is_file() and not path.exists():
        c.add(name, "", "missing file (the object's 3DGS PLY asset)")
        return
    if not c.regular(name):
        return
    try:
        cloud = read_gaussian_ply(path)
        table, _ = _vertex_table(path, path.read_bytes())
    except (ValueError, OSError) as err:
        c.add(name, "", str(err).split(": ", 1)[-1])
        return
    n = int(cloud.means.shape[0])
    if n < MIN_GAUSSIANS:
        c.add(name, "", f"{n} Gaussian(s); the tracker needs at least {MIN_GAUSSIANS}")
        return
    extent = float(np.ptp(np.asarray(cloud.means, np.float64), axis=0).max())
    if not extent > 0:
        c.add(name, "x/y/z", "every Gaussian has the same centre: the asset has no shape")
    lo, hi = np.log(SCALE_RANGE_M[0]), np.log(SCALE_RANGE_M[1])
    log_scales = np.stack([np.asarray(table[f"scale_{i}"], np.float64) for i in range(3)], -1)
    bad = np.flatnonzero(((log_scales < lo) | (log_scales > hi)).any(axis=1))
    if bad.size:
        v = log_scales[bad[0]]
        c.add(
            name,
            "scale_0..2",
            f"{bad.size} Gaussian(s) with log-scales outside [{lo:.1f}, {hi:.1f}] (scales "
            f"{SCALE_RANGE_M[0]:g} to {SCALE_RANGE_M[1]:g} m), first vertex {int(bad[0])}: "
            f"{np.round(v, 3).tolist()} (the file must store natural-log scales in metres)",
        )
    logits = np.asarray(table["opacity"], np.float64)
    lo, hi = OPACITY_LOGIT_RANGE
    bad = np.flatnonzero((logits < lo) | (logits > hi))
    if bad.size:
        c.add(
            name,
            "opacity",
            f"{bad.size} Gaussian(s) with an opacity logit outside [{lo:g}, {hi:g}], first "
            f"vertex {int(bad[0])}: {logits[bad[0]]:g} (the file must store logit(opacity))",
        )


def _check_joints2d(c: _Collector, joints: dict, meta: SequenceMeta) -> None:
    """Each hand's 2D joints and confidences (prefixed in a two-hand folder)."""
    n, name = meta.num_frames, L.JOINTS2D_FILE
    for side in meta.tracked_hands:
        uv_key, conf_key = (L.hand_key(key, meta.hand_prefix(side)) for key in ("uv", "conf"))
        c.array(name, joints, uv_key, (n, L.NUM_JOINTS, 2))
        conf = c.array(name, joints, conf_key, (n, L.NUM_JOINTS))
        if conf is not None and ((conf < 0) | (conf > 1)).any():
            c.add(name, conf_key, "confidences must lie in [0, 1]")
        elif conf is not None and not np.any(conf > 0):
            c.warn(
                name,
                conf_key,
                "no joint detected in any frame (every confidence is 0): the 2D joint term "
                "has nothing to fit",
            )
    _warn_unprefixed(c, name, joints, meta)


def validate_sequence(root: str | Path) -> list[Problem]:
    """Every problem of a sequence folder (empty list: valid)."""
    return check_sequence(root).problems


def check_sequence(root: str | Path) -> SequenceReport:
    """Every problem of a sequence folder, and every warning (no usable signal)."""
    root = Path(root)
    c = _Collector(root)
    report = SequenceReport(c.problems, c.warnings)
    if not root.is_dir():
        c.add("", "", "no such folder" if not root.exists() else "not a folder")
        return report
    try:
        from ._sequence import read_meta

        meta = read_meta(root)
    except FormatError as err:
        c.add(L.META_FILE, "", str(err).split(": ", 1)[-1])
        return report
    n = meta.num_frames
    _check_images(c, meta)
    _check_depth(c, meta)

    cams = c.npz(L.CAMERAS_FILE)
    if cams is not None:
        K = c.array(L.CAMERAS_FILE, cams, "K", (n, 3, 3))
        if K is not None:
            _check_intrinsics(c, K, meta)
        R = c.array(L.CAMERAS_FILE, cams, "R_wc", (n, 3, 3))
        if R is not None:
            _check_rotations(c, L.CAMERAS_FILE, "R_wc", R)
        c.array(L.CAMERAS_FILE, cams, "t_wc", (n, 3))

    joints = c.npz(L.JOINTS2D_FILE)
    if joints is not None:
        _check_joints2d(c, joints, meta)

    _check_contact(c, meta)

    init = c.npz(L.INIT_FILE)
    if init is not None:
        _check_state(c, L.INIT_FILE, init, meta, ground_truth=False)

    _check_gaussians(c)

    for key in ("object_mesh", "gt_object_mesh"):
        name = getattr(meta, key)
        if name is not None and not (root / name).is_file():
            what = "which is not a regular file" if (root / name).exists() else "which is missing"
            c.add(L.META_FILE, key, f"names {name!r}, {what}")

    _check_gt_hand_vertices(c, meta)
    gt = c.npz(L.GT_FILE, required=False)
    if gt is not None:
        _check_state(c, L.GT_FILE, gt, meta, ground_truth=True)
        mesh_name = meta.gt_object_mesh
        if mesh_name is not None and (root / mesh_name).is_file() and not c.problems:
            _check_gt_scale(c, root, mesh_name, root / L.GAUSSIANS_FILE, gt)
    return report


#: Largest relative difference between the scaled asset's and the true mesh's extents.
GT_SCALE_TOLERANCE = 0.15


def _check_gt_scale(c: _Collector, root: Path, mesh_name: str, asset_path: Path, gt) -> None:
    """gt.object_scale x the asset's extent must match the true mesh's extent (docs/FORMAT.md).

    The extents are compared along the mesh's longest principal axis, where a generated
    asset's smooth shape errors matter least, so those pass while a scale that does not map the
    asset to the true size (e.g. 1 for an asset at 0.8 x true size) is reported.
    """
    import trimesh

    from ._gaussian_ply import read_gaussian_ply

    try:
        mesh = trimesh.load(root / mesh_name, force="mesh", process=False)
        x_mesh = np.asarray(mesh.vertices, np.float64)
        means = np.asarray(read_gaussian_ply(asset_path).means, np.float64)
    except Exception as err:  # an unreadable mesh is a finding, not a crash
        c.add(mesh_name, "", f"cannot read the ground-truth mesh: {err}")
        return
    if len(x_mesh) < 4 or len(means) < 4:
        return
    scale = float(np.asarray(gt["object_scale"]))
    centre = x_mesh.mean(0)
    _, _, axes = np.linalg.svd(x_mesh - centre, full_matrices=False)
    extent_mesh = np.ptp((x_mesh - centre) @ axes[0])
    extent_asset = np.ptp((scale * means - centre) @ axes[0])
    ratio = extent_asset / max(extent_mesh, 1e-9)
    if abs(ratio - 1.0) > GT_SCALE_TOLERANCE:
        c.add(
            L.GT_FILE,
            "object_scale",
            f"object_scale {scale:.4g} makes the asset {ratio:.2f} x the length of the "
            f"ground-truth mesh; expected the scale that maps the asset to the true object "
            f"(within {GT_SCALE_TOLERANCE:.0%}, docs/FORMAT.md)",
        )


def require_valid(root: str | Path) -> None:
    """Raise `SequenceInvalidError` listing every problem, or return when the folder is valid."""
    problems = validate_sequence(root)
    if problems:
        raise SequenceInvalidError(Path(root), problems)
