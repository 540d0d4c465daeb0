"""Typed, frozen configuration of grag_jax, loaded from TOML with command-line overrides.

Every hyperparameter of the paper's Stage 3 lives here, with the paper's value as default;
``configs/default.toml`` repeats them and names where each comes from. A config is a tree of
frozen dataclasses, so it is hashable and can be passed as static data to jitted code.
Loading is strict: an unknown section or key, or a value of the wrong type, is an error that
names the key.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A configuration file or override that does not match the schema."""


@dataclasses.dataclass(frozen=True)
class WindowConfig:
    """Sliding-window layout of Stage 3."""

    size: int = 8
    """Frames per window |W| (paper, Supp. "Windowed optimization")."""
    stride: int = 7
    """Frames between window starts; size - stride frames overlap (paper: one)."""
    steps: int = 100
    """Optimiser steps per window (paper: 100 AdamW steps)."""
    pose_candidates: bool = True
    """Judge flipped and jumped object poses per frame before the solve (ours)."""
    candidate_margin: float = 0.1
    """A frame takes another candidate pose when its data loss drops by more than this."""
    jump_threshold_deg: float = 15.0
    """A frame this far from both neighbours (which agree) is offered the candidates."""
    hold_unseen_hand: bool = True
    """A hand's frames without image evidence (no mask pixel, no confident 2D joint in the
    image) keep their starting values moved by the seen frames' correction, instead of the
    smoothness term's extrapolation (ours; `grag_jax.tracker.hold_unseen_hands`)."""
    hands: str = "all"
    """Which hands of a two-hand folder the windows model (ours; ``WINDOW_HANDS``): "all"
    tracks both (docs/OBJECTIVE.md "Two hands"), "hand_side" only ``meta.hand_side``'s, the
    other hand's mask still hiding the object. A single-hand folder is the same either way."""


#: Values of `WindowConfig.hands`: every hand of the folder, or ``meta.hand_side``'s alone.
WINDOW_HANDS = ("all", "hand_side")

#: Learning-rate schedules of the AdamW window solve (`OptimizerConfig.lr_schedule`).
LR_SCHEDULES = ("constant", "cosine")


@dataclasses.dataclass(frozen=True)
class OptimizerConfig:
    """Stage 3 optimiser (paper, Supp. "Optimizer settings")."""

    solver: str = "adamw"
    """"adamw" (the paper's) or an optimistix solver: "bfgs", "nonlinear_cg"."""
    beta1: float = 0.9
    """AdamW first-moment decay."""
    beta2: float = 0.95
    """AdamW second-moment decay."""
    weight_decay: float = 0.0
    """AdamW decoupled weight decay."""
    lr_schedule: str = "constant"
    """"constant" (the paper's: every step at the full rate) or "cosine" (each rate falls from
    its value to 0 at the last step; ours, for presets with few steps: README "Presets")."""
    lr_object_translation: float = 2.5e-3
    """Learning rate of the object translation (metres)."""
    lr_object_rotation: float = 8e-4
    """Learning rate of the object rotation (tangent-space radians)."""
    lr_object_scale: float = 1e-3
    """Learning rate of the shared object scale."""
    lr_hand_articulation: float = 4e-4
    """Learning rate of the hand's 45 articulation parameters (radians)."""
    lr_hand_translation: float = 9e-4
    """Learning rate of the hand translation (metres)."""
    lr_hand_orientation: float = 5e-4
    """Learning rate of the hand global orientation (tangent-space radians)."""
    lr_hand_scale: float = 0.0
    """Learning rate of the shared hand scale (the paper's 2e-4; held by default, as the
    depth map's scale is estimated: the image terms cannot tell a larger hand from a farther
    one, and the hand's known size is what fixes the map's scale; docs/OBJECTIVE.md)."""
    lr_depth_scale: float = 1e-3
    """Learning rate of the depth map's scale (0: the map is metric, as the paper takes it;
    docs/OBJECTIVE.md "The depth map's scale")."""
    parallel_object_lr_factor: float = 3.0
    """Parallel mode: the object rotation's learning rate times this (README, "Modes")."""
    parallel_object_scale_factor: float = 9.0
    """Parallel mode: the object scale's learning rate times this. A scale that lags lets the
    image terms fit the outline of a wrongly sized object by turning it, and the turn stays
    (docs/OBJECTIVE.md, "Why the object rotation improves little"); at 9 times the paper's
    rate a window can correct a 30 % size error in its first third (README, "Modes")."""
    parallel_hand_lr_factor: float = 3.0
    """Parallel mode: the hand articulation's and translation's learning rates times this. A
    parallel window corrects the Stage 2 hand from the initialisation in its own 100 steps,
    and at the paper's rates those carry a joint at most 0.04 rad and the hand 9 cm, less
    than a poorly placed hand's distance error (README, "Modes"; docs/OBJECTIVE.md, "A hand
    that starts at the wrong distance")."""
    sequential_object_scale_factor: float = 3.0
    """Sequential mode: the object scale's and the depth map's scale's learning rates times
    this. At the paper's rate a window moves a scale by at most steps x rate (10 %), where
    generated assets are 10-30 % off in size (README, "Modes")."""
    object_scale_clamp: tuple[float, float] = (0.75, 2.0)
    """Object scale is clamped to this range times its initial value after every step."""
    hand_scale_clamp: tuple[float, float] = (0.98, 1.04)
    """Hand scale is clamped to this range times its initial value after every step."""
    depth_scale_clamp: tuple[float, float] = (0.8, 1.25)
    """The depth map's scale is clamped to this range after every step."""
    max_steps_optimistix: int = 100
    """Step budget of an optimistix solver (when solver is not "adamw")."""


@dataclasses.dataclass(frozen=True)
class WeightsConfig:
    """Loss weights of the Stage 3 objective (paper, Supp. "Loss weights"); all dynamic."""

    sog: float = 0.05
    """lambda_sog, weight of the (negated, normalised) SoG alignment energy."""
    silhouette: float = 100.0
    """lambda_sil, signed-distance silhouette term."""
    depth: float = 1000.0
    """lambda_depth, median-depth term."""
    joints2d: float = 50.0
    """lambda_j2d, 2D joint reprojection term (in normalised image units; docs/OBJECTIVE.md)."""
    contact: float = 1000.0
    """lambda_contact, contact attraction plus penetration."""
    smoothness: float = 100.0
    """lambda_smooth, second differences of translations and angular velocity (and of the hand's
    articulation and orientation: ours)."""
    penetration: float = 5.0
    """lambda_pen inside L_contact = L_near + lambda_pen L_pen (paper, Supp.)."""
    rotation_smoothness: float = 0.01
    """lambda_R on the object angular acceleration (m^2/rad^2); not given by the paper: ours
    weighs an angular acceleration like the linear one of a point 10 cm from the centre."""
    hand_articulation_smoothness: float = 0.001
    """lambda_A on the second differences of the hand's articulation (m^2/rad^2; ours: a joint
    angle's acceleration weighs like the linear one of a point 3 cm out, a finger segment)."""
    hand_orientation_smoothness: float = 0.01
    """lambda_O on the hand's angular acceleration (m^2/rad^2; ours: 10 cm, the hand's size,
    as lambda_R); 0 and lambda_A 0 are the paper's smoothness."""
    depth_slope: float = 1.0
    """Weight of the object's depth slope energy against the depth term's medians (both
    metres^2, inside lambda_depth; ours: 1, each counted alike; docs/OBJECTIVE.md "Depth")."""


@dataclasses.dataclass(frozen=True)
class TermsConfig:
    """Static switches of the objective's terms; turning one off is how ablations run."""

    sog: bool = True
    """SoG alignment energy E_t."""
    silhouette: bool = True
    """Signed-distance silhouette term."""
    depth: bool = True
    """Median-depth term."""
    joints2d: bool = True
    """2D joint reprojection term."""
    contact: bool = True
    """Contact attraction and penetration term."""
    smoothness: bool = True
    """Temporal smoothness term."""
    anisotropic: bool = False
    """Use the EWA anisotropic footprint instead of the isotropic one (paper's ablation)."""
    image_units: str = "normalised"
    """Unit of the silhouette distance and 2D joint residual: "pixels" or "normalised" (by the
    image width), in which the paper's weights balance the terms (ours; docs/OBJECTIVE.md)."""
    visibility_gate: bool = True
    """The hand-mask gate v_j of the SoG term and of the silhouette boundaries (paper)."""
    depth_mode: str = "unbiased"
    """"unbiased" (rendered depth read at the points' pixels, coupling of depth errors; ours)
    or "paper" (medians, c_t (z_o - z_h)^2 as written); docs/OBJECTIVE.md."""
    depth_coupling: bool = True
    """The depth term's contact coupling c_t (r_o - r_h)^2 (paper; false: the contact flags
    gate the contact term only, for the "w/o contact cues" ablation, docs/OBJECTIVE.md)."""
    coupling_moves_object: bool = False
    """Whether the depth coupling's gradient reaches the object (true: the paper's, hand and
    object pulled towards each other's depth error; false, ours: the object held in it, as in
    the contact term, so the hand follows the object's depth error and not the reverse;
    docs/OBJECTIVE.md "Contact")."""
    depth_rotation: bool = False
    """Whether the depth term's gradient reaches the object rotation (true: the paper's;
    false, ours: the rotation held in that term only, docs/OBJECTIVE.md "Depth")."""
    depth_scale_from_object: bool = True
    """Whether the object's depth residuals pull the depth map's scale (true); false: the hand
    alone sets it, the object reads the map at that scale (ours; docs/OBJECTIVE.md "The depth
    map's scale")."""
    depth_slope: bool = True
    """The depth term also compares the object's tilt with the depth map's: the part of the
    object's depth residual that a plane across its visible points explains (ours; false:
    the paper's medians alone, docs/OBJECTIVE.md "Depth")."""
    depth_slope_clip: float = 0.05
    """Metres each object point's depth residual may differ from their median in the slope
    fit: pixels that read another surface do not steer it (ours; dynamic)."""
    depth_articulation: bool = True
    """Whether the depth term's gradient reaches the hand's articulation, orientation and
    scale (the paper's: it does; false: the term moves the hand's translation only, ours,
    docs/OBJECTIVE.md)."""
    exact_contact_distance: bool = False
    """L_near as the exact nearest-Gaussian distance instead of the SDF grid (ours: the grid)."""
    contour_grid: int = 64
    """Cells per side of the occupancy grid that finds the rendered object contour (ours)."""
    depth_window: float = 0.0
    """Unbiased depth: with a value > 0 the hand's residual is the median over its visible
    surface, the residuals within this many metres of their lowest cluster (ours; 0, the
    default: the plain median, which the hand's own hidden front faces bias in a grasp;
    0.01 helps heavy occlusion and hurts light occlusion, docs/OBJECTIVE.md)."""
    self_occlusion: bool = True
    """The depth medians leave out points (hand vertices, object Gaussians) that a nearer
    part of their own shape covers, judged by geometry (ours; docs/OBJECTIVE.md, "Depth")."""
    occlusion_margin: float = 0.01
    """How much nearer (metres) a covering point must be: more than a finger's radius, so a
    surface slanting away does not hide itself (ours)."""
    contour_offset: bool = True
    """Compare the footprint's outline, not each contour Gaussian, with the mask boundary:
    each contour point's depth inside the outline is added to its SDT value (ours; false:
    the contour cells' depth grows the object by about half a cell per side)."""
    contour_min_cell: float = 1.0
    """The smallest contour cell in radii of the object's Gaussians seen at their mean depth:
    finer cells leave holes inside a compact object's footprint (ours; 0: the grid alone,
    docs/OBJECTIVE.md, "Silhouette")."""
    hand_contour_grid: int = 24
    """The same for the hand's silhouette vertices (ours)."""
    hand_outline: str = "exposed"
    """Of those, the vertices the silhouette keeps: "exposed" those on the outline of the
    whole projected hand, the others lie inside the silhouette (ours); "fan" those whose
    own projected fan leaves a gap; "grid" all (the grid test alone; docs/OBJECTIVE.md,
    "Silhouette")."""
    contact_fraction: float = 0.0
    """L_near averages the closest fraction of the contact zone (ours; 0: its closest vertex
    alone, the flag's own test; 1: the paper's mean over the zone)."""
    contact_filter: int = 3
    """Running-median width (frames, odd) applied to the per-frame contact flags before
    tracking: inside the sequence a flag that disagrees with both neighbours is taken as a
    flicker; at its ends the median may remove contact, never add it (ours; 1: the flags as
    given; offline modes only; `grag_jax.stages.filter_contact`, docs/OBJECTIVE.md
    "Contact")."""
    contact_margin: float = 0.01
    """Distance (metres) a contact vertex may keep from the object surface before L_near
    pulls it (ours, 1 cm: the flag's few millimetres plus the asset's surface error; 0: the
    paper's pull onto the surface; dynamic, changing it never recompiles)."""
    contact_moves_object: bool = False
    """Whether the contact term's gradient reaches the object pose and scale (true: the
    paper's joint pull; false, ours: contact and penetration move the hand only, which the
    ablation measures as better; docs/OBJECTIVE.md)."""
    knn_mode: str = "table"
    """SoG neighbours from the per-frame pixel table ("table", ours) or exact k-NN ("exact")."""
    frame_loop: str = "auto"
    """How a window's frames are evaluated: "auto", "map" or "vmap" (speed only)."""
    frame_devices: int = 1
    """Host devices a window's frames are spread over when windows are solved one at a time
    (sequential mode on a CPU split into devices, `--cpu-devices`): 1 none (default: no gain
    measured on 2 cores, README "CPU cores"), 0 ("auto") every device when the window length
    divides evenly, N that many (speed only; ours)."""


@dataclasses.dataclass(frozen=True)
class SoGConfig:
    """Sum-of-Gaussians representations (paper, Supp. "Object SoG projection")."""

    num_object_gaussians: int = 2000
    """Object Gaussians kept by farthest-point sampling of the asset."""
    gamma: float = 1.75
    """Isotropic radius factor: rho = gamma * mean of the three asset scales."""
    num_neighbours: int = 64
    """Nearest image Gaussians each projected object Gaussian is matched against."""
    neighbour_margin: float = 4.0
    """The neighbour table is computed for the pixel blocks within this many of the frame's
    largest image-Gaussian sigmas of the image SoG's extent; farther blocks take the nearest
    computed block's list (host time; 0: every block; ours, docs/OBJECTIVE.md)."""
    sigma_color: float = 0.15
    """Colour-kernel bandwidth sigma_c (RGB in [0, 1])."""
    max_image_gaussians: int = 1024
    """Padded size of each frame's image SoG; more leaves than this is an error."""
    opacity_threshold: float = 0.0
    """Asset Gaussians with opacity below this are dropped before sampling (0 keeps all)."""
    normalisation: str = "count"
    """E_t divided by the mean E_ii ("count": image Gaussians matched in full; ours), by
    sum_i E_ii ("self", in [0, 1]) or as the paper writes it ("none", pixel^2);
    docs/OBJECTIVE.md."""
    facing: bool = True
    """Only object Gaussians whose outward normal faces the camera enter E_t (ours)."""
    colour_space: str = "chromaticity"
    """Colours the colour kernel compares: "chromaticity" (colour over brightness, unchanged
    by shading; ours) or "rgb" (the paper); docs/OBJECTIVE.md."""


@dataclasses.dataclass(frozen=True)
class QuadtreeConfig:
    """Image SoG quadtree (paper, Supp. "Image SoG construction")."""

    max_depth: int = 6
    """Maximum subdivision depth."""
    variance_threshold: float = 0.04
    """A cell whose colour variance exceeds this is split."""
    min_cell: int = 8
    """Cells are not split below this side length (pixels)."""
    padding: int = 2
    """Padding of the object-mask bounding box (pixels)."""
    min_valid_ratio: float = 1e-6
    """Cells whose fraction of mask pixels is below this are dropped."""


@dataclasses.dataclass(frozen=True)
class OnlineConfig:
    """Online tracking (`grag_jax.online`): a sliding window refined as each frame arrives."""

    window: int = 4
    """Frames in the online window W, the newest and W - 1 older ones (ours: half the paper's
    |W| = 8, which halves the cost of a step; README "Online" gives the measured trade-off)."""
    steps: int = 8
    """AdamW steps per arriving frame (ours: the latency budget; each frame is refined in
    W - 1 pushes, so it receives (W - 1) x steps steps in all)."""
    object_lr_factor: float = 3.0
    """The object's rotation, translation and scale rates times this in the online window
    (ours: a frame receives (W - 1) x steps steps, not a window's 100; README "Online")."""
    first_frame_solves: int = 12
    """The stream's first frame is solved this many times (``steps`` each) before its result
    is returned (ours: the upstream's error and the scales' are corrected once, at the start,
    and the later frames' warm starts inherit the correction; README "Online")."""
    neighbour_cell: int = 16
    """Pixel block of the SoG neighbour table (the offline tracker's is 8): the host table
    costs about 8x less to build per frame, and each list is still the block's nearest image
    Gaussians (ours; docs/ONLINE.md)."""


@dataclasses.dataclass(frozen=True)
class GragConfig:
    """The whole configuration."""

    window: WindowConfig = dataclasses.field(default_factory=WindowConfig)
    """Sliding windows."""
    optimizer: OptimizerConfig = dataclasses.field(default_factory=OptimizerConfig)
    """Optimiser and clamps."""
    weights: WeightsConfig = dataclasses.field(default_factory=WeightsConfig)
    """Loss weights."""
    terms: TermsConfig = dataclasses.field(default_factory=TermsConfig)
    """Term switches."""
    sog: SoGConfig = dataclasses.field(default_factory=SoGConfig)
    """SoG representations."""
    quadtree: QuadtreeConfig = dataclasses.field(default_factory=QuadtreeConfig)
    """Image SoG quadtree."""
    online: OnlineConfig = dataclasses.field(default_factory=OnlineConfig)
    """Online tracking."""

    def replace(self, **overrides: Any) -> GragConfig:
        """A copy with dotted-key overrides, e.g. ``replace(**{"window.steps": 50})``."""
        return apply_overrides(self, overrides.items())


def default_config_path() -> Path:
    """``configs/default.toml`` of the source tree, or the copy packaged with grag_jax."""
    return preset_path("default")


#: Named configurations shipped in ``configs/`` (``grag-jax track --preset NAME``):
#: ``"default"``, the paper's values; ``"fast"`` (half the steps) and ``"fastest"`` (a quarter)
#: at larger rates (README, "Presets").
PRESETS = ("default", "fast", "fastest")


def preset_path(name: str) -> Path:
    """``configs/<name>.toml`` of the source tree, or the copy packaged with grag_jax."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}: expected one of {', '.join(PRESETS)}")
    here = Path(__file__).resolve()
    filename = f"{name}.toml"
    for candidate in (here.parents[2] / "configs" / filename, here.parent / filename):
        if candidate.is_file():
            return candidate
    return here.parents[2] / "configs" / filename


def _field_types(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _coerce(value: Any, annotation: Any, key: str, source: str) -> Any:
    origin = typing.get_origin(annotation)
    if annotation is bool:
        if isinstance(value, bool):
            return value
    elif annotation is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif annotation is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
    elif annotation is str:
        if isinstance(value, str):
            return value
    elif origin is tuple:
        args = typing.get_args(annotation)
        if isinstance(value, list | tuple) and len(value) == len(args):
            return tuple(_coerce(v, a, key, source) for v, a in zip(value, args, strict=True))
    elif origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(annotation):
            try:
                return _coerce(value, arg, key, source)
            except ConfigError:
                continue
    raise ConfigError(
        f"{source}: key '{key}' expects {_describe(annotation)}, got {value!r} "
        f"({type(value).__name__})"
    )


def _describe(annotation: Any) -> str:
    if typing.get_origin(annotation) is tuple:
        inner = ", ".join(_describe(a) for a in typing.get_args(annotation))
        return f"a list of [{inner}]"
    return getattr(annotation, "__name__", str(annotation))


def _build(cls: type, data: Mapping[str, Any], prefix: str, source: str) -> Any:
    types_ = _field_types(cls)
    kwargs = {}
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        if key not in types_:
            known = ", ".join(sorted(types_))
            raise ConfigError(f"{source}: unknown key '{dotted}' (known here: {known})")
        annotation = types_[key]
        if dataclasses.is_dataclass(annotation):
            if not isinstance(value, Mapping):
                raise ConfigError(f"{source}: '{dotted}' must be a table, got {value!r}")
            kwargs[key] = _build(annotation, value, dotted + ".", source)
        else:
            kwargs[key] = _coerce(value, annotation, dotted, source)
    config = cls(**kwargs)
    _check(config, prefix, source)
    return config


def _check(config: Any, prefix: str, source: str) -> None:
    """Value checks that types alone cannot express."""
    problems = []
    if isinstance(config, WindowConfig):
        if config.size < 2:
            problems.append(("size", "at least 2"))
        if not 1 <= config.stride <= config.size:
            problems.append(("stride", "between 1 and window.size"))
        if config.steps < 1:
            problems.append(("steps", "at least 1"))
        if config.hands not in WINDOW_HANDS:
            problems.append(("hands", "one of " + ", ".join(f'"{s}"' for s in WINDOW_HANDS)))
    if isinstance(config, OptimizerConfig):
        if config.solver not in ("adamw", "bfgs", "nonlinear_cg"):
            problems.append(("solver", 'one of "adamw", "bfgs", "nonlinear_cg"'))
        if config.lr_schedule not in LR_SCHEDULES:
            problems.append(("lr_schedule", "one of " + ", ".join(f'"{s}"' for s in LR_SCHEDULES)))
        if not config.lr_depth_scale >= 0:
            problems.append(("lr_depth_scale", "at least 0 (0: a metric depth map)"))
        for name in ("object_scale_clamp", "hand_scale_clamp", "depth_scale_clamp"):
            low, high = getattr(config, name)
            if not 0 < low <= 1.0 <= high:
                problems.append((name, "[low, high] with 0 < low <= 1 <= high"))
        for name in (
            "parallel_object_lr_factor",
            "parallel_object_scale_factor",
            "parallel_hand_lr_factor",
            "sequential_object_scale_factor",
        ):
            if not getattr(config, name) > 0:
                problems.append((name, "a positive number"))
    if isinstance(config, WeightsConfig):
        # A negative weight turns its term into a reward without bound (0 switches it off).
        for field in dataclasses.fields(config):
            if not 0 <= getattr(config, field.name) < float("inf"):
                problems.append((field.name, "a finite number >= 0 (0: the term off)"))
    if isinstance(config, TermsConfig):
        if config.image_units not in ("pixels", "normalised"):
            problems.append(("image_units", 'one of "pixels", "normalised"'))
        if config.hand_outline not in ("grid", "fan", "exposed"):
            problems.append(("hand_outline", 'one of "grid", "fan", "exposed"'))
        if not config.depth_window >= 0:
            problems.append(("depth_window", "at least 0 (metres)"))
        if not config.occlusion_margin >= 0:
            problems.append(("occlusion_margin", "at least 0 (metres)"))
        if config.frame_devices < 0:
            problems.append(("frame_devices", "at least 0 (0: auto)"))
        if config.contact_filter < 1 or config.contact_filter % 2 == 0:
            problems.append(("contact_filter", "an odd number of frames, at least 1"))
        if not config.contact_margin >= 0:
            problems.append(("contact_margin", "at least 0 (metres)"))
        if not config.contour_min_cell >= 0:
            problems.append(("contour_min_cell", "a number >= 0 (Gaussian radii)"))
        if not config.depth_slope_clip > 0:
            problems.append(("depth_slope_clip", "a positive number (metres)"))
        if not 0 <= config.contact_fraction <= 1:
            problems.append(("contact_fraction", "in [0, 1] (0: the closest vertex alone)"))
    if isinstance(config, SoGConfig):
        if config.normalisation not in ("none", "self", "count"):
            problems.append(("normalisation", 'one of "none", "self", "count"'))
        if config.colour_space not in ("rgb", "chromaticity"):
            problems.append(("colour_space", 'one of "rgb", "chromaticity"'))
        if config.num_neighbours < 1 or config.num_neighbours > config.max_image_gaussians:
            problems.append(("num_neighbours", "between 1 and max_image_gaussians"))
        if not config.neighbour_margin >= 0:
            problems.append(("neighbour_margin", "at least 0 (0: every block)"))
    if isinstance(config, OnlineConfig):
        if config.window < 2:
            problems.append(("window", "at least 2"))
        if config.steps < 1:
            problems.append(("steps", "at least 1"))
        if config.neighbour_cell < 1:
            problems.append(("neighbour_cell", "at least 1"))
        if not config.object_lr_factor > 0:
            problems.append(("object_lr_factor", "a positive number"))
        if config.first_frame_solves < 1:
            problems.append(("first_frame_solves", "at least 1"))
    for key, expected in problems:
        raise ConfigError(f"{source}: key '{prefix}{key}' must be {expected}")


def load_config(path: str | Path | None = None, overrides: Iterable[str] = ()) -> GragConfig:
    """Load a TOML config (default: ``configs/default.toml``) and apply ``key=value`` overrides.

    Overrides are dotted keys with TOML values: ``window.steps=50``,
    ``optimizer.object_scale_clamp=[0.5, 2.0]``, ``optimizer.solver="bfgs"`` (quotes optional
    for strings). A file may set any subset of keys; the rest keep the paper's defaults.
    """
    source = str(path) if path is not None else str(default_config_path())
    file_path = Path(source)
    if path is None and not file_path.is_file():
        data: dict[str, Any] = {}
    else:
        try:
            with open(file_path, "rb") as handle:
                data = tomllib.load(handle)
        except FileNotFoundError as err:
            raise ConfigError(f"{source}: config file not found") from err
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"{source}: not valid TOML: {err}") from err
    config = _build(GragConfig, data, "", source)
    return apply_overrides(config, (_split_override(o) for o in overrides))


def _split_override(text: str) -> tuple[str, Any]:
    if "=" not in text:
        raise ConfigError(f"override '{text}': expected key=value, e.g. window.steps=50")
    key, raw = text.split("=", 1)
    key, raw = key.strip(), raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # A bare word is a string: optimizer.solver=bfgs.
    return key, value


def apply_overrides(config: GragConfig, overrides: Iterable[tuple[str, Any]]) -> GragConfig:
    """Apply ``(dotted_key, value)`` pairs, type-checked like file values."""
    data = to_dict(config)
    for key, value in overrides:
        parts = key.split(".")
        node = data
        for part in parts[:-1]:
            if part not in node or not isinstance(node[part], dict):
                raise ConfigError(f"override: unknown key '{key}'")
            node = node[part]
        if parts[-1] not in node or isinstance(node[parts[-1]], dict):
            raise ConfigError(f"override: unknown key '{key}'")
        node[parts[-1]] = value
    return _build(GragConfig, data, "", "override")


def to_dict(config: Any) -> dict[str, Any]:
    """Plain nested dict of a config (tuples become lists, as in TOML)."""
    out = {}
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if dataclasses.is_dataclass(value):
            out[field.name] = to_dict(value)
        elif isinstance(value, tuple):
            out[field.name] = list(value)
        else:
            out[field.name] = value
    return out


def to_toml(config: GragConfig) -> str:
    """Serialise a config to TOML text that `load_config` reads back to an equal config."""
    lines = []
    for section, values in to_dict(config).items():
        lines.append(f"[{section}]")
        for key, value in values.items():
            lines.append(f"{key} = {_toml_value(value)}")
        lines.append("")
    return "\n".join(lines)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)
