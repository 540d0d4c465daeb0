"""What the viewers show, gathered once: per-layer posed hands, object poses and per-frame numbers.

A *layer* is one estimate of the sequence: a tracking result, the Stage 1-2 initialisation or
the ground truth. Each carries world hand vertices and joints for every frame, the object pose
and scale, and its per-frame numbers (the tracker's window loss; CD_h, rotation, translation
error and MPJPE against the ground truth when the sequence has it). A layer of a two-hand
sequence or result carries both hands: its own (the sequence's ``hand_side``) and the other one,
drawn in a lighter shade of the layer's colour. The browser viewer, the overlay video and the
Rerun recording all draw from the same `ViewerScene`.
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
    "OTHER_HAND_LIGHTEN",
    "RESULT_COLORS",
    "Layer",
    "ViewerScene",
    "ViewerInputError",
    "load_scene",
    "other_hand_color",
    "resolve_sequence",
]

#: Hand colours (RGB 0-255): results cycle through these; init and ground truth have their own.
RESULT_COLORS = ((255, 140, 40), (170, 90, 235), (40, 190, 200), (230, 70, 120))
#: Hand colour of the initialisation layer.
INIT_COLOR = (90, 140, 255)
#: Hand colour of the ground-truth layer.
GT_COLOR = (60, 200, 90)

#: How far the other hand's colour moves from the layer's colour toward white (0-1): a layer's
#: own hand is drawn in its colour, the second hand of a two-hand layer in this lighter shade.
OTHER_HAND_LIGHTEN = 0.55

#: The object asset drawn per result layer: the most opaque Gaussians, up to this many.
MAX_SPLATS = 20_000


class ViewerInputError(ValueError):
    """A result or sequence the viewer cannot show; the message names the file and field."""


def other_hand_color(color: tuple[int, int, int]) -> tuple[int, int, int]:
    """The lighter shade of a layer's ``color`` that its second hand is drawn in."""
    return tuple(int(round(c + OTHER_HAND_LIGHTEN * (255 - c))) for c in color)


@dataclass(frozen=True)
class Layer:
    """One estimate of the sequence, in the world frame (metres).

    ``kind`` is ``"result"``, ``"init"`` or ``"gt"``; ``metrics`` maps a name with its unit
    (``rot_err_deg``) to [N] per-frame values (NaN where undefined). ``hand_vertices`` and
    ``joints`` are the ``side`` hand (the sequence's ``hand_side``, the hand single-hand code
    reads); ``other_hands`` holds the other hand of a two-hand layer as (vertices, joints).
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
    #: Which hand ``hand_vertices`` and ``joints`` are.
    side: str = "right"
    #: The other hand of a two-hand layer: side -> (vertices [N, V, 3], joints [N, 21, 3]).
    other_hands: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    @property
    def hands(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Every hand of the layer, side -> (vertices, joints), its own ``side`` first."""
        return {self.side: (self.hand_vertices, self.joints), **self.other_hands}

    def hand_color(self, side: str) -> tuple[int, int, int]:
        """The colour hand ``side`` is drawn in: the layer's, or its lighter shade."""
        return self.color if side == self.side else other_hand_color(self.color)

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
    hand_faces: np.ndarray  # [F, 3] the hand model's faces (the sequence's hand_side)
    splats: SplatAsset
    asset_means: np.ndarray  # [G, 3] every Gaussian's mean, object-local (for CD_h)
    #: Each side's faces, for every hand the scene draws (the left model's are re-wound).
    side_faces: dict[str, np.ndarray] = field(default_factory=dict)

    def faces(self, side: str) -> np.ndarray:
        """The faces of hand ``side``'s mesh."""
        return self.side_faces.get(side, self.hand_faces)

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
    """Per-frame CD_h (cm^2), rotation (deg), translation (mm) errors and MPJPE (mm) vs ``gt``.

    The hand metrics are those of the layer's own hand (``layer.side``); a layer with two hands
    scored against a ground truth with both adds each hand's MPJPE as ``mpjpe_mm_<side>``.
    """
    from ..evaluation import (
        hand_relative_chamfer,
        mpjpe_mm,
        rotation_error_deg,
        translation_error_mm,
    )

    gt_hands = gt.hands
    gt_joints = gt_hands.get(layer.side, (None, gt.joints))[1]
    out = {
        "rot_err_deg": rotation_error_deg(layer.object_R, gt.object_R),
        "trans_err_mm": translation_error_mm(layer.object_t, gt.object_t),
        "mpjpe_mm": mpjpe_mm(layer.joints, gt_joints),
    }
    if layer.other_hands:
        for side, (_, joints) in layer.hands.items():
            if side in gt_hands:
                out[f"mpjpe_mm_{side}"] = mpjpe_mm(joints, gt_hands[side][1])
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
            gt_joints[:, 0],
        )
        out["cd_h_sq_cm2"] = np.array([c.cd_sq_cm2 for c in cdh])
    return out


def _main_side(sides, hand_side: str) -> str:
    """The hand a layer's single-hand fields hold: the sequence's ``hand_side`` when present."""
    return hand_side if hand_side in sides else sorted(sides)[0]


def _result_hands(path: Path, states: dict, models: dict, seq_path: Path) -> dict:
    """Each hand of a result, side -> (world vertices, joints): stored vertices or posed."""
    from ..formats import hand_key

    hands = {}
    for side, res in states.items():
        model = models[side]
        if res.hand_vertices is not None:
            verts = np.asarray(res.hand_vertices, np.float32)
            if verts.shape[1] != model.num_vertices:
                field_name = hand_key("hand_vertices", side if len(states) > 1 else None)
                raise ViewerInputError(
                    f"{_result_file(path)}: field '{field_name}' has {verts.shape[1]} vertices "
                    f"per frame, expected {model.num_vertices} (the hand model of {seq_path})"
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
        hands[side] = (verts, res.joints3d)
    return hands


def _sequence_hands(reader, kind: str, models: dict) -> tuple[dict, dict] | None:
    """The init (``kind="init"``) or ground truth of every hand of the sequence: (side -> state,
    side -> (world vertices, joints)), or None without ground truth. Stored true vertices are
    used where their shape fits the hand model."""
    states, hands = {}, {}
    for side in reader.hands:
        view = reader.hand_view(side)
        st = view.init() if kind == "init" else view.ground_truth()
        if st is None:
            return None
        model = models[side]
        stored = view.gt_hand_vertices() if kind == "gt" else None
        shape_ok = stored is not None and stored.shape[1:] == (model.num_vertices, 3)
        if shape_ok and st.joints3d is not None:
            hands[side] = (np.asarray(stored, np.float32), np.asarray(st.joints3d, np.float64))
        else:
            hands[side] = _posed_hands(
                model,
                st.hand_betas,
                st.hand_pose,
                st.hand_global_orient,
                st.hand_transl,
                st.hand_scale,
            )
        states[side] = st
    return states, hands


def _layer(name, kind, color, hand_side, hands, state, **extra) -> Layer:
    """A `Layer` of ``hands`` (side -> (vertices, joints)) and ``state``'s object pose."""
    side = _main_side(hands, hand_side)
    verts, joints = hands[side]
    return Layer(
        name=name,
        kind=kind,
        color=color,
        hand_vertices=verts,
        joints=joints,
        object_R=np.asarray(state.object_R, np.float64),
        object_t=np.asarray(state.object_t, np.float64),
        object_scale=float(state.object_scale),
        side=side,
        other_hands={s: h for s, h in hands.items() if s != side},
        **extra,
    )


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
    defaults to the one named in the first result's ``result.json``. A two-hand sequence's
    init and ground-truth layers, and a two-hand result's layer, carry both hands; a
    single-hand result is the sequence's ``hand_side`` hand.
    """
    from ..evaluation import load_hand_results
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
    hand_side = reader.meta.hand_side
    loaded = []
    for p in paths:
        try:
            states = load_hand_results(p, side=hand_side)
        except (ValueError, OSError) as err:
            raise ViewerInputError(str(err)) from None
        frames = next(iter(states.values())).num_frames
        if frames != n:
            raise ViewerInputError(
                f"{_result_file(p)}: field 'object_R' has {frames} frames, expected "
                f"{n} (the frames of {seq_path})"
            )
        loaded.append(states)
    if not reader.gaussians_path.is_file():
        raise ViewerInputError(f"{reader.gaussians_path}: missing (the object's Gaussian asset)")
    cloud = read_gaussian_ply(reader.gaussians_path)
    sides = sorted({*reader.hands, *(s for states in loaded for s in states)})
    try:
        models = {s: load_hand_model(reader.meta.hand_model, s, root=reader.root) for s in sides}
    except (ValueError, OSError) as err:
        raise ViewerInputError(f"{seq_path / 'meta.json'}: {err}") from None

    if names is None:
        names = _layer_names(paths)
    layers: list[Layer] = []
    for i, (p, states, name) in enumerate(zip(paths, loaded, names, strict=True)):
        hands = _result_hands(p, states, models, seq_path)
        main = states[_main_side(states, hand_side)]
        losses = _window_losses(_result_file(p), n)
        layers.append(
            _layer(
                name,
                "result",
                RESULT_COLORS[i % len(RESULT_COLORS)],
                hand_side,
                hands,
                main,
                metrics={} if losses is None else {"window_loss": losses},
                object_local=main.object_points,
            )
        )
    gt_found = False
    for name, kind, color, wanted in (
        ("init", "init", INIT_COLOR, with_init),
        ("ground truth", "gt", GT_COLOR, with_gt),
    ):
        found = _sequence_hands(reader, kind, models) if wanted else None
        if found is None:
            continue
        states, hands = found
        gt_found = gt_found or kind == "gt"
        layers.append(
            _layer(name, kind, color, hand_side, hands, states[_main_side(states, hand_side)])
        )
    splats = splat_asset(cloud, max_splats=MAX_SPLATS)
    scene = ViewerScene(
        sequence=reader,
        layers=layers,
        hand_faces=np.asarray(models[hand_side].faces),
        splats=splats,
        asset_means=np.asarray(cloud.means, np.float64),
        side_faces={s: np.asarray(m.faces) for s, m in models.items()},
    )
    if with_metrics and gt_found:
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
