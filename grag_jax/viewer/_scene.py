"""What the viewers show, gathered once: per-layer posed hands, object poses and per-frame numbers.

A *layer* is one estimate of the sequence: a tracking result, the Stage 1-2 initialisation or
the ground truth. Each carries world hand vertices and joints for every frame, the object pose
and scale, and its per-frame numbers (the tracker's window loss; CD_h, rotation, translation
error and MPJPE against the ground truth when the sequence has it). The browser viewer, the
overlay video and the Rerun recording all draw from the same `ViewerScene`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._splats import SplatAsset, splat_asset

__all__ = [
    "INIT_COLOR",
    "GT_COLOR",
    "RESULT_COLORS",
    "Layer",
    "ViewerScene",
    "ViewerInputError",
    "load_scene",
    "resolve_sequence",
]

#: Hand colours (RGB 0-255): results cycle through these; init and ground truth have their own.
RESULT_COLORS = ((255, 140, 40), (170, 90, 235), (40, 190, 200), (230, 70, 120))
#: Hand colour of the initialisation layer.
INIT_COLOR = (90, 140, 255)
#: Hand colour of the ground-truth layer.
GT_COLOR = (60, 200, 90)

#: The object asset drawn per result layer: the most opaque Gaussians, up to this many.
MAX_SPLATS = 20_000


class ViewerInputError(ValueError):
    """A result or sequence the viewer cannot show; the message names the file and field."""


@dataclass(frozen=True)
class Layer:
    """One estimate of the sequence, in the world frame (metres).

    ``kind`` is ``"result"``, ``"init"`` or ``"gt"``; ``metrics`` maps a name with its unit
    (``rot_err_deg``) to [N] per-frame values (NaN where undefined).
    """

    name: str
    kind: str
    color: tuple[int, int, int]
    hand_vertices: np.ndarray  # [N, V, 3] float32
    joints: np.ndarray  # [N, 21, 3]
    object_R: np.ndarray  # [N, 3, 3]
    object_t: np.ndarray  # [N, 3]
    object_scale: float
    metrics: dict[str, np.ndarray] = field(default_factory=dict)
    #: The layer's own object shape (object-local points) when its result stores one.
    object_local: np.ndarray | None = None

    @property
    def num_frames(self) -> int:
        return int(self.object_R.shape[0])

    def object_points(self, local: np.ndarray, frame: int) -> np.ndarray:
        """Object-local points [P, 3] posed at ``frame``."""
        return self.object_scale * local @ self.object_R[frame].T + self.object_t[frame]


@dataclass
class ViewerScene:
    """Everything the viewers draw for one sequence and its layers."""

    sequence: object  # grag_jax.formats.SequenceReader
    layers: list[Layer]
    hand_faces: np.ndarray  # [F, 3]
    splats: SplatAsset
    asset_means: np.ndarray  # [G, 3] every Gaussian's mean, object-local (for CD_h)

    @property
    def num_frames(self) -> int:
        return int(self.sequence.num_frames)

    @property
    def fps(self) -> float:
        return float(self.sequence.meta.fps)

    def layer(self, name: str) -> Layer:
        for layer in self.layers:
            if layer.name == name:
                return layer
        raise KeyError(f"no layer {name!r} (have {[la.name for la in self.layers]})")

    def frame_rgb(self, frame: int) -> np.ndarray:
        """The input RGB frame [H, W, 3] uint8."""
        from ..formats import frame_name, read_image

        name = frame_name(frame, self.sequence.meta.rgb_suffix)
        return read_image(self.sequence.root / "rgb" / name, color=True)


def _result_file(path: Path) -> Path:
    return path / "result.npz" if path.is_dir() else path


def resolve_sequence(results: list[Path], sequence: Path | None) -> Path:
    """The sequence folder: ``sequence`` when given, else the one named in ``result.json``."""
    if sequence is not None:
        return Path(sequence)
    for res in results:
        summary = _result_file(Path(res)).parent / "result.json"
        if summary.is_file():
            try:
                named = json.loads(summary.read_text()).get("sequence")
            except (OSError, json.JSONDecodeError):
                named = None
            if named:
                return Path(named)
    raise ViewerInputError(
        f"{results[0]}: result.json names no 'sequence'; give the sequence folder with --seq"
    )


def _window_losses(path: Path, n: int) -> np.ndarray | None:
    """Per frame, the last objective value of the last window that covers it (or None)."""
    with np.load(path, allow_pickle=False) as data:
        if "loss_history" not in data.files or "window_starts" not in data.files:
            return None
        history = np.asarray(data["loss_history"], np.float64)
        starts = np.asarray(data["window_starts"], np.int64)
    if history.ndim != 2 or len(history) != len(starts) or len(starts) == 0:
        return None
    owner = np.searchsorted(starts, np.arange(n), side="right") - 1
    return history[np.clip(owner, 0, len(starts) - 1), -1]


def _check_result_file(path: Path) -> None:
    if not path.is_file():
        raise ViewerInputError(f"{path}: no tracking result here (expected result.npz)")


def _posed_hands(model, betas, pose, orient, transl, scale) -> tuple[np.ndarray, np.ndarray]:
    from ..hand import posed_hand

    verts, joints = posed_hand(model, betas, pose, orient)
    world = lambda x: float(scale) * x + np.asarray(transl)[:, None]  # noqa: E731
    return world(verts).astype(np.float32), world(joints)


def _gt_object_points(reader) -> np.ndarray | None:
    """Object-local points of the true shape (gt mesh vertices), for CD_h."""
    if reader.gt_mesh_path is None or not reader.gt_mesh_path.is_file():
        return None
    import trimesh

    mesh = trimesh.load(reader.gt_mesh_path, force="mesh", process=False)
    return np.asarray(mesh.vertices, np.float64)


def layer_metrics(layer: Layer, gt: Layer, pred_local: np.ndarray, gt_local: np.ndarray | None):
    """Per-frame CD_h (cm^2), rotation (deg), translation (mm) errors and MPJPE (mm) vs ``gt``."""
    from ..evaluation import (
        hand_relative_chamfer,
        mpjpe_mm,
        rotation_error_deg,
        translation_error_mm,
    )

    out = {
        "rot_err_deg": rotation_error_deg(layer.object_R, gt.object_R),
        "trans_err_mm": translation_error_mm(layer.object_t, gt.object_t),
        "mpjpe_mm": mpjpe_mm(layer.joints, gt.joints),
    }
    if gt_local is not None:
        # The recipe of grag_jax.evaluation.evaluate_sequence (same seeds and sample sizes), so
        # the panel agrees with `grag-jax eval`.
        sub = np.random.default_rng(0).permutation(len(pred_local))[:3000]
        pose = lambda la, x: (
            la.object_scale * np.einsum("tij,pj->tpi", la.object_R, x)
            + (  # noqa: E731
                la.object_t[:, None]
            )
        )
        cdh = hand_relative_chamfer(
            pose(layer, pred_local[sub]),
            layer.joints[:, 0],
            # The true mesh in asset coordinates (x_mesh = gt.object_scale * x_asset).
            pose(gt, gt_local / gt.object_scale),
            gt.joints[:, 0],
        )
        out["cd_h_sq_cm2"] = np.array([c.cd_sq_cm2 for c in cdh])
    return out


def load_scene(
    results: list[str | Path],
    sequence: str | Path | None = None,
    *,
    names: list[str] | None = None,
    with_init: bool = True,
    with_gt: bool = True,
    with_metrics: bool = True,
) -> ViewerScene:
    """Read results and their sequence into a `ViewerScene`.

    Every input is checked (files exist, frame counts agree) before any hand is posed.
    ``results`` are folders holding ``result.npz`` or the files themselves; the sequence
    defaults to the one named in the first result's ``result.json``.
    """
    from ..evaluation import load_result
    from ..formats import FormatError, open_sequence, read_gaussian_ply
    from ..hand import load_hand_model

    paths = [Path(r) for r in results]
    for p in paths:
        _check_result_file(_result_file(p))
    seq_path = resolve_sequence(paths, None if sequence is None else Path(sequence))
    try:
        reader = open_sequence(seq_path)
    except (FormatError, OSError) as err:
        raise ViewerInputError(f"{seq_path}: not a readable sequence ({err})") from None
    n = reader.num_frames
    loaded = []
    for p in paths:
        try:
            res = load_result(p)
        except (ValueError, OSError) as err:
            raise ViewerInputError(str(err)) from None
        if res.num_frames != n:
            raise ViewerInputError(
                f"{_result_file(p)}: field 'object_R' has {res.num_frames} frames, expected "
                f"{n} (the frames of {seq_path})"
            )
        loaded.append(res)
    if not reader.gaussians_path.is_file():
        raise ViewerInputError(f"{reader.gaussians_path}: missing (the object's Gaussian asset)")
    cloud = read_gaussian_ply(reader.gaussians_path)
    try:
        model = load_hand_model(reader.meta.hand_model, reader.meta.hand_side, root=reader.root)
    except (ValueError, OSError) as err:
        raise ViewerInputError(f"{seq_path / 'meta.json'}: {err}") from None

    if names is None:
        names = _layer_names(paths)
    layers: list[Layer] = []
    for i, (p, res, name) in enumerate(zip(paths, loaded, names, strict=True)):
        if res.hand_vertices is not None:
            verts = np.asarray(res.hand_vertices, np.float32)
            if verts.shape[1] != model.num_vertices:
                raise ViewerInputError(
                    f"{_result_file(p)}: field 'hand_vertices' has {verts.shape[1]} vertices per "
                    f"frame, expected {model.num_vertices} (the hand model of {seq_path})"
                )
        else:
            verts, _ = _posed_hands(
                model,
                res.hand_betas,
                res.hand_pose,
                res.hand_global_orient,
                res.hand_transl,
                res.hand_scale,
            )
        losses = _window_losses(_result_file(p), n)
        layers.append(
            Layer(
                name=name,
                kind="result",
                color=RESULT_COLORS[i % len(RESULT_COLORS)],
                hand_vertices=verts,
                joints=res.joints3d,
                object_R=res.object_R,
                object_t=res.object_t,
                object_scale=res.object_scale,
                metrics={} if losses is None else {"window_loss": losses},
                object_local=res.object_points,
            )
        )
    states = []
    if with_init:
        states.append(("init", "init", INIT_COLOR, reader.init()))
    gt_state = reader.ground_truth() if with_gt else None
    if gt_state is not None:
        states.append(("ground truth", "gt", GT_COLOR, gt_state))
    for name, kind, color, st in states:
        stored = reader.gt_hand_vertices() if kind == "gt" else None
        shape_ok = stored is not None and stored.shape[1:] == (model.num_vertices, 3)
        if shape_ok and st.joints3d is not None:
            verts, joints = np.asarray(stored, np.float32), np.asarray(st.joints3d, np.float64)
        else:
            verts, joints = _posed_hands(
                model,
                st.hand_betas,
                st.hand_pose,
                st.hand_global_orient,
                st.hand_transl,
                st.hand_scale,
            )
        layers.append(
            Layer(
                name=name,
                kind=kind,
                color=color,
                hand_vertices=verts,
                joints=joints,
                object_R=np.asarray(st.object_R, np.float64),
                object_t=np.asarray(st.object_t, np.float64),
                object_scale=float(st.object_scale),
            )
        )
    splats = splat_asset(cloud, max_splats=MAX_SPLATS)
    scene = ViewerScene(
        sequence=reader,
        layers=layers,
        hand_faces=np.asarray(model.faces),
        splats=splats,
        asset_means=np.asarray(cloud.means, np.float64),
    )
    if with_metrics and gt_state is not None:
        add_metrics(scene)
    return scene


def add_metrics(scene: ViewerScene) -> None:
    """Fill every non-gt layer's per-frame errors against the ground-truth layer (in place)."""
    gt = next((la for la in scene.layers if la.kind == "gt"), None)
    if gt is None:
        return
    gt_local = _gt_object_points(scene.sequence)
    for la in scene.layers:
        if la.kind != "gt":
            local = scene.asset_means if la.object_local is None else la.object_local
            la.metrics.update(layer_metrics(la, gt, np.asarray(local, np.float64), gt_local))


def _layer_names(paths: list[Path]) -> list[str]:
    """Short unique names: the result folder's name, disambiguated by its parents."""
    folders = [(p if p.is_dir() else p.parent).resolve() for p in paths]
    names = [f.name for f in folders]
    depth = 1
    while len(set(names)) < len(names) and depth < 4:
        depth += 1
        names = ["/".join(f.parts[-depth:]) for f in folders]
    if len(set(names)) < len(names):
        names = [f"{n} #{i + 1}" for i, n in enumerate(names)]
    return names
