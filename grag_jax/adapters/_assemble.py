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

from pathlib import Path
from typing import Any

import numpy as np

from ..formats import (
    GaussianCloud,
    HandObjectState,
    SequenceMeta,
    SequenceWriter,
    read_gaussian_ply,
)
from ._da3 import da3_depth_at, depth_to_pointmap, read_da3, rescale_intrinsics
from ._dynhamr import read_dynhamr
from ._frames import AdapterError, align_to_frames, read_frames
from ._hold import read_hold_build
from ._masks import read_label_masks, read_mask_folder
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
    hand: np.ndarray,
    obj: np.ndarray,
    kernel: int,
) -> tuple[np.ndarray | None, dict | None, dict]:
    from ..stages import contact_from_masks, load_contact_intervals, parse_contact_intervals

    if contact is None:
        flags = np.asarray(contact_from_masks(hand, obj, kernel_size=kernel), np.float32)
        return flags, None, {"contact": f"mask proximity, {kernel}x{kernel} max-pool dilation"}
    if isinstance(contact, dict):
        parsed = parse_contact_intervals(contact)
        where = "given dict"
    else:
        parsed = load_contact_intervals(contact)
        where = Path(contact).name
    return None, parsed.to_dict(), {"contact": f"VLM intervals ({where})"}


def _write(
    out: Path,
    meta: SequenceMeta,
    rgb: np.ndarray,
    obj: np.ndarray,
    hand: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    R_wc: np.ndarray,
    t_wc: np.ndarray,
    joints: tuple[np.ndarray, np.ndarray],
    init: HandObjectState,
    contact_flags: np.ndarray | None,
    contact_intervals: dict | None,
    gaussians: GaussianCloud | None,
    gaussians_file: Path | None,
    overwrite: bool,
) -> Path:
    with SequenceWriter(out, meta, overwrite=overwrite) as writer:
        for i in range(meta.num_frames):
            d = depth[i]
            if meta.depth_kind == "pointmap":
                d = depth_to_pointmap(K[i], d)
            writer.write_frame(i, rgb[i], obj[i], hand[i], d)
        writer.write_cameras(K, R_wc, t_wc)
        writer.write_joints2d(*joints)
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


def import_sequence(
    out: str | Path,
    *,
    frames: str | Path,
    fps: float = 10.0,
    source_fps: float | None = None,
    object_masks: str | Path | None = None,
    hand_masks: str | Path | None = None,
    label_masks: str | Path | None = None,
    da3: str | Path | None = None,
    da3_scale: float = 1.0,
    da3_min_conf: float | None = None,
    dynhamr: str | Path,
    dynhamr_track: int | None = None,
    sam3d_ply: str | Path,
    sam3d_poses: str | Path,
    sam3d_frame: int = 0,
    fix_flips: bool = True,
    contact: str | Path | dict | None = None,
    contact_kernel: int = 3,
    hand_side: str = "right",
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
        object_masks, hand_masks: folders of binary PNGs (one per frame), or
        label_masks: a folder of HOLD label images instead.
        da3: DA3 ``results.npz`` (depth, intrinsics, extrinsics); ``da3_scale`` multiplies its
            depth and translations; depth with confidence below ``da3_min_conf`` is dropped.
        dynhamr: Dyn-HaMR ``*_world_results.npz``; the track of ``hand_side`` (or
            ``dynhamr_track``) is used.
        sam3d_ply, sam3d_poses: SAM 3D Objects' Gaussian PLY and its layout poses (see
            `grag_jax.adapters.read_sam3d_poses`); a single pose belongs to ``sam3d_frame``.
        fix_flips: undo half-turn flips in the object trajectory (Stage 2's consistency check).
        contact: a VLM answer (JSON file or dict); None uses the mask-proximity fallback with a
            ``contact_kernel`` x ``contact_kernel`` dilation.
        cameras: "da3" or "dynhamr" (default: "da3" when a DA3 file is given). The hand is
            moved into the chosen cameras' world frame by frame.
        depth_kind: "pointmap" (back-projected camera-frame XYZ) or "depth" (z only).
        joints2d: "project" or "none" (see module docs).
        hand_model: a path to a MANO .pkl or glTF hand (recorded in meta.json, so tracking and
            evaluation load the same model), or a loaded `grag_jax.hand.HandModel` (recorded
            by its ``name``); default: the procedural hand of that side.

    Every per-frame upstream array must cover either the resampled frames or every source
    frame (see `align_to_frames`).
    """
    out = Path(out)
    if depth_kind not in ("pointmap", "depth"):
        raise AdapterError(f"depth_kind must be 'pointmap' or 'depth', got {depth_kind!r}")
    model, model_name = _hand_model(hand_model, hand_side)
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
        obj, hand = read_label_masks(label_masks, hand_side=hand_side, size=(h, w))
        obj = align_to_frames(obj, src, what=f"{label_masks}")
        hand = align_to_frames(hand, src, what=f"{label_masks}")
        info["masks"] = "HOLD label images"
    else:
        if object_masks is None or hand_masks is None:
            raise AdapterError("give object_masks and hand_masks folders, or label_masks")
        obj = align_to_frames(
            read_mask_folder(object_masks, size=(h, w)), src, what=str(object_masks)
        )
        hand = align_to_frames(read_mask_folder(hand_masks, size=(h, w)), src, what=str(hand_masks))
        info["masks"] = "binary PNGs per class"

    track = read_dynhamr(dynhamr, hand_side=hand_side, track=dynhamr_track)
    dh = {
        k: align_to_frames(getattr(track, k), src, what=f"{dynhamr}: {k}")
        for k in ("pose", "global_orient", "transl", "K", "R_wc", "t_wc")
    }
    info["dynhamr"] = {"file": Path(dynhamr).name, "track": track.track}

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
        Q, q = camera_change(dh["R_wc"], dh["t_wc"], R_wc, t_wc)
        orient, transl = transform_mano(
            dh["global_orient"], dh["transl"], Q, q, _rest_wrist(model, track.betas)
        )
        info["hand_world"] = "moved from Dyn-HaMR's world to DA3's through each frame's camera"
    elif cameras == "dynhamr":
        K, R_wc, t_wc = dh["K"], dh["R_wc"], dh["t_wc"]
        orient, transl = dh["global_orient"], dh["transl"]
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

    init = HandObjectState(
        object_R=obj_R,
        object_t=obj_t,
        object_scale=obj_s,
        hand_pose=dh["pose"],
        hand_global_orient=orient,
        hand_transl=transl,
        hand_betas=track.betas,
        hand_scale=1.0,
    )
    joints, how = _joints(joints2d, model, init, K, R_wc, t_wc, (h, w))
    info["joints2d"] = how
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


def import_hold(
    out: str | Path,
    build: str | Path,
    *,
    hand_side: str = "right",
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
        fps: the frame rate of HOLD's frames (HOLD does not store it).
        gaussians: a 3DGS PLY in HOLD's object-local frame to use as the asset; default: one
            built from HOLD's canonical object points, coloured from the first frame.
        hand_model: the MANO model HOLD used, a path or a `HandModel` (its ``hands_mean``
            converts HOLD's articulation to the flat-hand convention); default: the procedural
            hand (hands_mean = 0).
    Other arguments as in `import_sequence`.
    """
    import cv2

    from ..geometry import project_points

    out = Path(out)
    model, model_name = _hand_model(hand_model, hand_side)
    hold = read_hold_build(build, hand_side=hand_side)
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
    obj, hand = read_label_masks(Path(build) / "mask", hand_side=hand_side, size=(h, w))
    hands_mean = np.asarray(model.hands_mean, np.float64)
    init = HandObjectState(
        object_R=hold.object_R,
        object_t=hold.object_t,
        object_scale=hold.object_scale,
        hand_pose=hold.hand_pose_relative + hands_mean,
        hand_global_orient=hold.hand_global_orient,
        hand_transl=hold.hand_transl,
        hand_betas=hold.hand_betas,
        hand_scale=1.0,
    )
    info: dict[str, Any] = {
        "importer": "grag-jax import hold",
        "build": Path(build).name,
        "cameras": "RQ decomposition of data.npy cameras.world_mat_i",
        "hand_pose": "HOLD articulation + hands_mean of the hand model "
        f"({model.name}, |hands_mean| = {float(np.linalg.norm(hands_mean)):.3f})",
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
    joints, how = _joints(joints2d, model, init, hold.K, hold.R_wc, hold.t_wc, (h, w))
    info["joints2d"] = how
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
