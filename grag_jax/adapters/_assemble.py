"""Assemble a sequence folder (format v1) from upstream outputs, in one call.

`import_sequence` combines frames (video or images), masks, Depth Anything 3, Dyn-HaMR,
SAM 3D Objects and a VLM answer; `import_hold` converts a HOLD ``build/`` folder. Each
conversion is done by the per-source modules (their docstrings state the conventions); this
module only chooses the common camera, moves the hand into its world, and fills the fields no
upstream provides:

* **2D joints**: projected from the imported hand (``hand_forward`` joints through the
  sequence cameras), confidence 1 where the joint is in front of the camera and inside the
  image, else 0; or all-zero confidence (``joints2d="none"``). Projected joints agree with the
  initial hand by construction, so with them L_j2d acts as a prior towards the initialisation.
* **Depth**: 0 (unknown) where no depth source is given (HOLD, or no DA3 file).
* **Contact**: the VLM answer when given (stored as intervals, converted with the recorded
  frame timestamps), else the mask-proximity fallback.
* **Gaussian asset** for HOLD: isotropic Gaussians on the canonical object points.

What was done is written to ``meta.json`` under ``source`` (files, frame correspondence,
conventions, derived fields), so every imported number can be traced back.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..formats import (
    HAND_SIDES,
    GaussianCloud,
    HandObjectState,
    SequenceMeta,
    SequenceWriter,
    read_gaussian_ply,
)
from ._da3 import da3_depth_at, depth_to_pointmap, read_da3, rescale_intrinsics
from ._dynhamr import read_dynhamr_hands
from ._frames import AdapterError, align_to_frames, read_frames
from ._hold import read_hold_build
from ._masks import read_label_hand_masks, read_mask_folder
from ._rigid import camera_change, transform_mano
from ._sam3d import read_sam3d_poses, sam3d_world_trajectory

__all__ = [
    "gaussians_from_points",
    "import_hold",
    "import_sequence",
    "project_hand_joints",
]


def _hand_model(model, side: str):
    """(HandModel, the name meta.json records) of ``model``: None (the procedural hand), a
    path to a MANO .pkl or glTF hand (recorded as that absolute path, which
    `grag_jax.hand.load_hand_model` resolves), or a loaded `HandModel`."""
    from ..hand import load_hand_model

    if model is None:
        model = "procedural"
    if isinstance(model, str | Path):
        name = model if model == "procedural" else str(Path(model).expanduser().resolve())
        try:
            return load_hand_model(name, side), name
        except ValueError as err:
            raise AdapterError(str(err)) from None
    if model.side != side:
        raise AdapterError(f"the hand model is a {model.side} hand, the sequence tracks the {side}")
    return model, model.name


def _sides(hands: str, hand_side: str) -> tuple[str, ...]:
    """The hands to import: ``(hand_side,)`` for ``hands="one"``, both for ``"both"``."""
    if hand_side not in HAND_SIDES:
        raise AdapterError(f"hand_side must be 'right' or 'left', got {hand_side!r}")
    if hands == "one":
        return (hand_side,)
    if hands == "both":
        return HAND_SIDES
    raise AdapterError(f"hands must be 'one' or 'both', got {hands!r}")


def _hand_models(model, sides: tuple[str, ...], hand_side: str) -> tuple[dict, str]:
    """``({side: HandModel}, the name meta.json records)`` for the imported hands.

    ``model`` is what `_hand_model` takes, used for every side (a MANO file serves both: the
    other side is its mirror), or a ``{side: model}`` mapping (two loaded models, one per
    side); meta.json records the name of ``hand_side``'s model.
    """
    if isinstance(model, Mapping):
        missing = sorted(set(sides) - set(model))
        if missing:
            raise AdapterError(f"hand_model: no model for the {missing} hand (one per hand)")
        resolved = {side: _hand_model(model[side], side) for side in sides}
    else:
        resolved = {side: _hand_model(model, side) for side in sides}
    return {side: m for side, (m, _) in resolved.items()}, resolved[hand_side][1]


def _meta_hands(sides: tuple[str, ...]) -> tuple[str, ...] | None:
    """``SequenceMeta.hands``: the sides of a two-hand folder; None (as before) for one hand."""
    return sides if len(sides) == 2 else None


def _rest_wrist(model, betas: np.ndarray) -> np.ndarray:
    from ..hand import rest_joints

    return np.asarray(rest_joints(model, np.asarray(betas, np.float64))[0], np.float64)


def project_hand_joints(
    model,
    state: HandObjectState,
    K: np.ndarray,
    R_wc: np.ndarray,
    t_wc: np.ndarray,
    size: tuple[int, int],
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 21, 2) pixels and (N, 21) confidence of the hand's joints in every frame.

    Confidence is 1 for joints in front of the camera and inside the ``(H, W)`` image (pixel
    centres at integers, so inside means ``-0.5 <= u < W - 0.5``), else 0.
    """
    import jax.numpy as jnp

    from ..geometry import project_points
    from ..hand import hand_forward

    out = hand_forward(
        model,
        jnp.asarray(state.hand_betas, jnp.float64),
        jnp.asarray(state.hand_pose, jnp.float64),
        jnp.asarray(state.hand_global_orient, jnp.float64),
        jnp.asarray(state.hand_transl, jnp.float64),
        state.hand_scale,
    )
    uv, _, valid = project_points(K, R_wc, t_wc, out.joints)
    uv = np.asarray(uv, np.float64)
    h, w = size
    inside = (
        np.asarray(valid)
        & (uv[..., 0] >= -0.5)
        & (uv[..., 0] < w - 0.5)
        & (uv[..., 1] >= -0.5)
        & (uv[..., 1] < h - 0.5)
    )
    uv = np.where(np.isfinite(uv), uv, 0.0)
    return uv.astype(np.float32), inside.astype(np.float32)


def gaussians_from_points(
    points: np.ndarray,
    colors: np.ndarray | None = None,
    *,
    neighbours: int = 3,
    opacity: float = 0.9,
) -> GaussianCloud:
    """Isotropic Gaussians on a point set: scale = half the mean distance to the k nearest.

    Half the neighbour spacing makes neighbouring Gaussians meet at about one standard
    deviation, so the cloud covers the surface without gaps or heavy overlap.
    """
    from scipy.spatial import cKDTree

    points = np.asarray(points, np.float64)
    n = points.shape[0]
    if n < 2:
        raise AdapterError(f"need at least 2 object points for a Gaussian asset, got {n}")
    k = min(neighbours, n - 1)
    dist, _ = cKDTree(points).query(points, k=k + 1)
    spacing = np.maximum(dist[:, 1:].mean(axis=1), 1e-6)
    scales = np.repeat(0.5 * spacing[:, None], 3, axis=1)
    colors = np.full((n, 3), 0.5) if colors is None else np.clip(colors, 0.0, 1.0)
    rotations = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    return GaussianCloud(
        means=points.astype(np.float32),
        colors=np.asarray(colors, np.float32),
        opacities=np.full(n, opacity, np.float32),
        scales=scales.astype(np.float32),
        rotations=rotations.astype(np.float32),
    )


def _contact(
    contact: str | Path | dict | None,
    hand: dict[str, np.ndarray],
    obj: np.ndarray,
    kernel: int,
) -> tuple[dict | None, dict | None, dict]:
    """Per hand of ``hand`` (``{side: masks}``): contact flags (the mask-proximity fallback,
    each hand's mask against the object's) or VLM intervals (one answer, or with two hands a
    per-hand answer `parse_hand_contact_intervals` reads), and what meta.json records."""
    from ..stages import (
        contact_from_masks,
        load_contact_intervals,
        load_hand_contact_intervals,
        parse_contact_intervals,
        parse_hand_contact_intervals,
    )

    sides = tuple(hand)
    if contact is None:
        flags = {
            side: np.asarray(contact_from_masks(m, obj, kernel_size=kernel), np.float32)
            for side, m in hand.items()
        }
        how = f"mask proximity, {kernel}x{kernel} max-pool dilation"
        return flags, None, {"contact": how + (" (each hand's mask)" if len(sides) > 1 else "")}
    where = "given dict" if isinstance(contact, dict) else Path(contact).name
    if len(sides) > 1:
        if isinstance(contact, dict):
            parsed = parse_hand_contact_intervals(contact, hands=sides, source=where)
        else:
            parsed = load_hand_contact_intervals(contact, hands=sides)
        intervals = {side: p.to_dict() for side, p in parsed.items()}
        return None, intervals, {"contact": f"VLM intervals per hand ({where})"}
    if isinstance(contact, dict):
        parsed = parse_contact_intervals(contact)
    else:
        parsed = load_contact_intervals(contact)
    return None, {sides[0]: parsed.to_dict()}, {"contact": f"VLM intervals ({where})"}


def _write(
    out: Path,
    meta: SequenceMeta,
    rgb: np.ndarray,
    obj: np.ndarray,
    hand: dict[str, np.ndarray],
    depth: np.ndarray,
    K: np.ndarray,
    R_wc: np.ndarray,
    t_wc: np.ndarray,
    joints: dict[str, tuple[np.ndarray, np.ndarray]],
    init: dict[str, HandObjectState],
    contact_flags: dict | None,
    contact_intervals: dict | None,
    gaussians: GaussianCloud | None,
    gaussians_file: Path | None,
    overwrite: bool,
) -> Path:
    """Write the folder; every per-hand value is a ``{side: value}`` mapping over
    ``meta.tracked_hands`` (one key for a single-hand folder)."""
    with SequenceWriter(out, meta, overwrite=overwrite) as writer:
        for i in range(meta.num_frames):
            d = depth[i]
            if meta.depth_kind == "pointmap":
                d = depth_to_pointmap(K[i], d)
            writer.write_frame(i, rgb[i], obj[i], {s: m[i] for s, m in hand.items()}, d)
        writer.write_cameras(K, R_wc, t_wc)
        writer.write_joints2d(
            {s: j[0] for s, j in joints.items()}, {s: j[1] for s, j in joints.items()}
        )
        writer.write_contact(flags=contact_flags, intervals=contact_intervals)
        writer.write_init(init)
        if gaussians_file is not None:
            writer.copy_file(gaussians_file, "object/gaussians.ply")
        else:
            writer.write_gaussians(gaussians)
    return out


def _joints(
    mode: str, model, init: HandObjectState, K, R_wc, t_wc, size
) -> tuple[tuple[np.ndarray, np.ndarray], str]:
    n = K.shape[0]
    if mode == "project":
        return project_hand_joints(model, init, K, R_wc, t_wc, size), (
            "projected from the imported hand (hand_forward joints), confidence 1 inside the image"
        )
    if mode == "none":
        return (np.zeros((n, 21, 2), np.float32), np.zeros((n, 21), np.float32)), (
            "none (confidence 0)"
        )
    raise AdapterError(f"joints2d must be 'project' or 'none', got {mode!r}")


def _hand_mask_folders(hand_masks, sides: tuple[str, ...]) -> dict[str, str | Path]:
    """``{side: folder}`` of the binary hand masks: one folder for one hand, a
    ``{"left": DIR, "right": DIR}`` mapping for two."""
    if isinstance(hand_masks, Mapping):
        if set(hand_masks) != set(sides):
            raise AdapterError(
                f"hand_masks: expected one folder per hand {list(sides)}, got {sorted(hand_masks)}"
            )
        return dict(hand_masks)
    if len(sides) > 1:
        raise AdapterError(
            "hand_masks: two hands take one folder per hand, {'left': DIR, 'right': DIR} "
            "(--left-hand-masks, --right-hand-masks), or label_masks"
        )
    return {sides[0]: hand_masks}


def _track_indices(dynhamr_track, sides: tuple[str, ...]) -> dict[str, int] | None:
    """``dynhamr_track`` as `read_dynhamr_hands`' ``tracks``: an index for one hand, a
    ``{side: index}`` mapping (or None: chosen by ``is_right``)."""
    if dynhamr_track is None or isinstance(dynhamr_track, Mapping):
        return dynhamr_track
    if len(sides) > 1:
        raise AdapterError(
            "dynhamr_track: two hands take one track per hand, {'left': i, 'right': j} "
            "(--left-track, --right-track)"
        )
    return {sides[0]: int(dynhamr_track)}


def _to_world(dh: dict[str, np.ndarray], model, betas, R_wc, t_wc) -> tuple[np.ndarray, ...]:
    """(global_orient, transl) of a Dyn-HaMR track in the world of the cameras
    ``(R_wc, t_wc)``: moved through each frame's shared camera, or unchanged when those are
    the track's own cameras."""
    if np.array_equal(dh["R_wc"], R_wc) and np.array_equal(dh["t_wc"], t_wc):
        return dh["global_orient"], dh["transl"]
    Q, q = camera_change(dh["R_wc"], dh["t_wc"], R_wc, t_wc)
    return transform_mano(dh["global_orient"], dh["transl"], Q, q, _rest_wrist(model, betas))


def import_sequence(
    out: str | Path,
    *,
    frames: str | Path,
    fps: float = 10.0,
    source_fps: float | None = None,
    object_masks: str | Path | None = None,
    hand_masks: str | Path | Mapping[str, str | Path] | None = None,
    label_masks: str | Path | None = None,
    da3: str | Path | None = None,
    da3_scale: float = 1.0,
    da3_min_conf: float | None = None,
    dynhamr: str | Path,
    dynhamr_track: int | Mapping[str, int] | None = None,
    sam3d_ply: str | Path,
    sam3d_poses: str | Path,
    sam3d_frame: int = 0,
    fix_flips: bool = True,
    contact: str | Path | dict | None = None,
    contact_kernel: int = 3,
    hand_side: str = "right",
    hands: str = "one",
    cameras: str | None = None,
    depth_kind: str = "pointmap",
    joints2d: str = "project",
    hand_model=None,
    overwrite: bool = False,
) -> Path:
    """Build a sequence folder from a video and the outputs of the preprocessing models.

    Args:
        out: the sequence folder to create.
        frames: a video file or an image folder; resampled to ``fps`` by nearest timestamp.
        source_fps: frame rate of an image folder (default ``fps``), or an override for a video.
        object_masks, hand_masks: folders of binary PNGs (one per frame; with two hands
            ``hand_masks = {"left": DIR, "right": DIR}``), or
        label_masks: a folder of HOLD label images instead.
        da3: DA3 ``results.npz`` (depth, intrinsics, extrinsics); ``da3_scale`` multiplies its
            depth and translations; depth with confidence below ``da3_min_conf`` is dropped.
        dynhamr: Dyn-HaMR ``*_world_results.npz``; the track of each imported hand (by its
            ``is_right`` flags, or ``dynhamr_track``: an index, with two hands
            ``{"left": i, "right": j}``) is used.
        sam3d_ply, sam3d_poses: SAM 3D Objects' Gaussian PLY and its layout poses (see
            `grag_jax.adapters.read_sam3d_poses`); a single pose belongs to ``sam3d_frame``.
        fix_flips: undo half-turn flips in the object trajectory (Stage 2's consistency check).
        contact: a VLM answer (JSON file or dict; with two hands a per-hand answer
            ``{"left": ..., "right": ...}``); None uses the mask-proximity fallback with a
            ``contact_kernel`` x ``contact_kernel`` dilation (per hand).
        hand_side: the tracked hand; with ``hands="both"`` the hand single-hand consumers use.
        hands: "one" (the ``hand_side`` hand) or "both" (a two-hand folder, docs/FORMAT.md).
        cameras: "da3" or "dynhamr" (default: "da3" when a DA3 file is given; "dynhamr" takes
            the cameras of ``hand_side``'s track). Each hand is moved into the chosen
            cameras' world frame by frame.
        depth_kind: "pointmap" (back-projected camera-frame XYZ) or "depth" (z only).
        joints2d: "project" or "none" (see module docs).
        hand_model: a path to a MANO .pkl or glTF hand (recorded in meta.json, so tracking and
            evaluation load the same model), or a loaded `grag_jax.hand.HandModel` (recorded
            by its ``name``; with two hands a ``{"left": ..., "right": ...}`` mapping); default:
            the procedural hand of each side.

    Every per-frame upstream array must cover either the resampled frames or every source
    frame (see `align_to_frames`).
    """
    out = Path(out)
    if depth_kind not in ("pointmap", "depth"):
        raise AdapterError(f"depth_kind must be 'pointmap' or 'depth', got {depth_kind!r}")
    sides = _sides(hands, hand_side)
    models, model_name = _hand_models(hand_model, sides, hand_side)
    src = read_frames(frames, fps=fps, source_fps=source_fps)
    n, h, w = src.rgb.shape[:3]
    info: dict[str, Any] = {
        "importer": "grag-jax import",
        "frames": Path(frames).name,
        "source_fps": src.source_fps,
        "num_source_frames": src.num_source_frames,
        "source_frame_indices": src.source_indices.tolist(),
        "frame_times": src.frame_times.tolist(),
    }

    if label_masks is not None:
        obj, hand = read_label_hand_masks(label_masks, hands=sides, size=(h, w))
        obj = align_to_frames(obj, src, what=f"{label_masks}")
        hand = {s: align_to_frames(m, src, what=f"{label_masks}") for s, m in hand.items()}
        info["masks"] = "HOLD label images"
    else:
        if object_masks is None or hand_masks is None:
            raise AdapterError("give object_masks and hand_masks folders, or label_masks")
        obj = align_to_frames(
            read_mask_folder(object_masks, size=(h, w)), src, what=str(object_masks)
        )
        hand = {
            s: align_to_frames(read_mask_folder(folder, size=(h, w)), src, what=str(folder))
            for s, folder in _hand_mask_folders(hand_masks, sides).items()
        }
        info["masks"] = "binary PNGs per class"

    tracks = read_dynhamr_hands(dynhamr, hands=sides, tracks=_track_indices(dynhamr_track, sides))
    dh = {
        side: {
            k: align_to_frames(getattr(track, k), src, what=f"{dynhamr}: {k}")
            for k in ("pose", "global_orient", "transl", "K", "R_wc", "t_wc")
        }
        for side, track in tracks.items()
    }
    info["dynhamr"] = {"file": Path(dynhamr).name}
    if len(sides) == 1:
        info["dynhamr"]["track"] = tracks[hand_side].track
    else:
        info["dynhamr"]["tracks"] = {side: track.track for side, track in tracks.items()}

    depth = np.zeros((n, h, w))
    if cameras is None:
        cameras = "da3" if da3 is not None else "dynhamr"
    if da3 is not None:
        result = read_da3(da3)
        depth = align_to_frames(
            da3_depth_at(result, (h, w), scale=da3_scale, min_conf=da3_min_conf),
            src,
            what=f"{da3}: depth",
        )
        info["da3"] = {
            "file": Path(da3).name,
            "processed_size": list(result.size),
            "scale": da3_scale,
            "min_conf": da3_min_conf,
        }
    if cameras == "da3":
        if da3 is None:
            raise AdapterError("cameras='da3' needs a DA3 results file")
        K = align_to_frames(
            rescale_intrinsics(result.K, result.size, (h, w)), src, what=f"{da3}: intrinsics"
        )
        R_wc = align_to_frames(result.R_wc, src, what=f"{da3}: extrinsics")
        t_wc = align_to_frames(result.t_wc * da3_scale, src, what=f"{da3}: extrinsics")
        info["hand_world"] = "moved from Dyn-HaMR's world to DA3's through each frame's camera"
    elif cameras == "dynhamr":
        K, R_wc, t_wc = (dh[hand_side][k] for k in ("K", "R_wc", "t_wc"))
        info["hand_world"] = "Dyn-HaMR's world (cameras from Dyn-HaMR)"
    else:
        raise AdapterError(f"cameras must be 'da3' or 'dynhamr', got {cameras!r}")
    info["cameras"] = cameras

    poses = read_sam3d_poses(sam3d_poses)
    obj_R, obj_t, obj_s, posed = sam3d_world_trajectory(poses, R_wc, t_wc, frame=sam3d_frame)
    info["sam3d"] = {
        "ply": Path(sam3d_ply).name,
        "poses": Path(sam3d_poses).name,
        "posed_frames": posed.tolist(),
        "conversion": "PyTorch3D row-vector layout, camera x/y flipped to OpenCV",
    }
    if fix_flips:
        from ..stages import FLIP_GROUP, fix_orientation_flips

        # Detect in JAX, apply in float64 here (JAX may run in float32).
        _, correction, flipped = fix_orientation_flips(obj_R)
        obj_R = obj_R @ np.asarray(FLIP_GROUP)[np.asarray(correction)]
        info["sam3d"]["flipped_frames"] = np.flatnonzero(np.asarray(flipped)).tolist()
    try:
        read_gaussian_ply(sam3d_ply)
    except ValueError as err:
        raise AdapterError(str(err)) from err

    init = {}
    for side, track in tracks.items():
        orient, transl = _to_world(dh[side], models[side], track.betas, R_wc, t_wc)
        init[side] = HandObjectState(
            object_R=obj_R,
            object_t=obj_t,
            object_scale=obj_s,
            hand_pose=dh[side]["pose"],
            hand_global_orient=orient,
            hand_transl=transl,
            hand_betas=track.betas,
            hand_scale=1.0,
        )
    joints = _all_joints(joints2d, models, init, K, R_wc, t_wc, (h, w), info)
    flags, intervals, how = _contact(contact, hand, obj, contact_kernel)
    info.update(how)
    if da3 is None:
        info["depth"] = "none given: 0 (unknown)"
    meta = SequenceMeta(
        num_frames=n,
        fps=float(fps),
        width=w,
        height=h,
        hand_side=hand_side,
        depth_kind=depth_kind,
        hand_model=model_name,
        source=info,
        hands=_meta_hands(sides),
    )
    return _write(
        out,
        meta,
        src.rgb,
        obj,
        hand,
        depth,
        K,
        R_wc,
        t_wc,
        joints,
        init,
        flags,
        intervals,
        None,
        Path(sam3d_ply),
        overwrite,
    )


def _all_joints(mode: str, models: dict, init: dict, K, R_wc, t_wc, size, info: dict) -> dict:
    """`_joints` of every hand (``{side: (uv, conf)}``), recording how in ``info``."""
    joints = {}
    for side, state in init.items():
        joints[side], info["joints2d"] = _joints(mode, models[side], state, K, R_wc, t_wc, size)
    return joints


def _hands_mean_note(model) -> str:
    """How HOLD's articulation was made flat-hand, for meta.json."""
    hands_mean = np.asarray(model.hands_mean, np.float64)
    return (
        "HOLD articulation + hands_mean of the hand model "
        f"({model.name}, |hands_mean| = {float(np.linalg.norm(hands_mean)):.3f})"
    )


def import_hold(
    out: str | Path,
    build: str | Path,
    *,
    hand_side: str = "right",
    hands: str = "one",
    fps: float = 10.0,
    gaussians: str | Path | None = None,
    contact: str | Path | dict | None = None,
    contact_kernel: int = 3,
    joints2d: str = "project",
    hand_model=None,
    overwrite: bool = False,
) -> Path:
    """Convert a HOLD ``build/`` folder into a sequence folder.

    Args:
        build: the HOLD build folder (``image/``, ``mask/``, ``data.npy``).
        hands: "one" (``entities.<hand_side>``) or "both" (a bimanual build's
            ``entities.left`` and ``entities.right``, masks from labels 250 and 150).
        fps: the frame rate of HOLD's frames (HOLD does not store it).
        gaussians: a 3DGS PLY in HOLD's object-local frame to use as the asset; default: one
            built from HOLD's canonical object points, coloured from the first frame.
        hand_model: the MANO model HOLD used, a path or a `HandModel` (its ``hands_mean``
            converts HOLD's articulation to the flat-hand convention; with two hands a path
            serves both sides, loaded models are given as ``{"left": ..., "right": ...}``);
            default: the procedural hand (hands_mean = 0).
    Other arguments as in `import_sequence`.
    """
    import cv2

    from ..geometry import project_points

    out = Path(out)
    sides = _sides(hands, hand_side)
    models, model_name = _hand_models(hand_model, sides, hand_side)
    hold = read_hold_build(build, hand_side=hand_side, hands=sides)
    n = len(hold.image_paths)
    rgb = []
    for p in hold.image_paths:
        image = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if image is None:
            raise AdapterError(f"{p}: not a readable image")
        rgb.append(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
    rgb = np.stack(rgb)
    h, w = rgb.shape[1:3]
    if not hold.mask_paths:
        raise AdapterError(f"{build}: no mask/ folder (HOLD label images are required)")
    obj, hand = read_label_hand_masks(Path(build) / "mask", hands=sides, size=(h, w))
    init = {
        side: HandObjectState(
            object_R=hold.object_R,
            object_t=hold.object_t,
            object_scale=hold.object_scale,
            hand_pose=hold.hands[side].pose_relative
            + np.asarray(models[side].hands_mean, np.float64),
            hand_global_orient=hold.hands[side].global_orient,
            hand_transl=hold.hands[side].transl,
            hand_betas=hold.hands[side].betas,
            hand_scale=1.0,
        )
        for side in sides
    }
    if len(sides) == 1:
        pose_note = _hands_mean_note(models[hand_side])
    else:
        pose_note = {side: _hands_mean_note(models[side]) for side in sides}
    info: dict[str, Any] = {
        "importer": "grag-jax import hold",
        "build": Path(build).name,
        "cameras": "RQ decomposition of data.npy cameras.world_mat_i",
        "hand_pose": pose_note,
        "depth": "none in HOLD: 0 (unknown)",
    }
    asset = None
    if gaussians is None:
        # Colour each canonical point from the first frame in which it lands on the object.
        pts_w = hold.object_scale * hold.object_points @ hold.object_R[0].T + hold.object_t[0]
        uv, _, valid = project_points(hold.K[0], hold.R_wc[0], hold.t_wc[0], pts_w)
        uv = np.rint(np.asarray(uv)).astype(int)
        inside = (
            np.asarray(valid) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        )
        colors = np.full((len(pts_w), 3), 0.5)
        sel = np.flatnonzero(inside)
        on_obj = sel[obj[0][uv[sel, 1], uv[sel, 0]]]
        colors[on_obj] = rgb[0][uv[on_obj, 1], uv[on_obj, 0]] / 255.0
        asset = gaussians_from_points(hold.object_points, colors)
        info["gaussians"] = "isotropic Gaussians on entities.object['pts.cano'] (de-normalised)"
    else:
        try:
            read_gaussian_ply(gaussians)
        except ValueError as err:
            raise AdapterError(str(err)) from err
        info["gaussians"] = Path(gaussians).name
    joints = _all_joints(joints2d, models, init, hold.K, hold.R_wc, hold.t_wc, (h, w), info)
    flags, intervals, how = _contact(contact, hand, obj, contact_kernel)
    info.update(how)
    meta = SequenceMeta(
        num_frames=n,
        fps=float(fps),
        width=w,
        height=h,
        hand_side=hand_side,
        depth_kind="depth",
        hand_model=model_name,
        source=info,
        hands=_meta_hands(sides),
    )
    depth = np.zeros((n, h, w))
    return _write(
        out,
        meta,
        rgb,
        obj,
        hand,
        depth,
        hold.K,
        hold.R_wc,
        hold.t_wc,
        joints,
        init,
        flags,
        intervals,
        asset,
        None if gaussians is None else Path(gaussians),
        overwrite,
    )
