"""Synthetic hand-object sequences with exact ground truth (see docs/SYNTH.md).

Procedural or scanned textured objects, a grasp synthesised on the hand model, reach / grasp /
manipulate / release motion, a static or moving camera, a numpy z-buffer renderer, and
configurable Stage 1-2 errors on everything the tracker receives; with ``hands="both"`` two
hands in a handover, a two-hand carry or a hold-and-twist (`SCENARIOS`).
"""

from ._generate import (
    CONTACT_THRESHOLD,
    HAND_CLEARANCE,
    HandTrack,
    SynthConfig,
    SynthScene,
    build_scene,
    generate_sequence,
    render_frame,
)
from ._grasp import Grasp, close_on_surface, hand_frame, principal_axes, synthesize_grasp
from ._hidden_hand import hide_hand
from ._input_errors import InputErrors, perturb_inputs
from ._mesh_sdf import MeshSDF, mesh_distance
from ._montage import draw_frame, sequence_montage
from ._noise import (
    NOISE_LEVELS,
    NoiseLevel,
    noise_level,
    perturb_masks,
    perturb_occluded_joints2d,
    smooth_noise,
    with_mask_noise,
    with_occluded_joints,
)
from ._objects import (
    PROCEDURAL_OBJECTS,
    TexturedMesh,
    load_object,
    load_textured_mesh,
    make_bottle,
    make_mug,
    make_printed_box,
    ycb_object_ids,
    ycb_root,
)
from ._raster import Backdrop, RenderMesh, RenderResult, render_scene
from ._trajectory import (
    SCENARIOS,
    BimanualSchedule,
    HandSchedule,
    bimanual_schedule,
    camera_path,
    look_at,
    phase_schedule,
)

__all__ = [
    "CONTACT_THRESHOLD",
    "HAND_CLEARANCE",
    "NOISE_LEVELS",
    "PROCEDURAL_OBJECTS",
    "SCENARIOS",
    "Backdrop",
    "BimanualSchedule",
    "Grasp",
    "HandSchedule",
    "HandTrack",
    "InputErrors",
    "MeshSDF",
    "NoiseLevel",
    "RenderMesh",
    "RenderResult",
    "SynthConfig",
    "SynthScene",
    "TexturedMesh",
    "bimanual_schedule",
    "build_scene",
    "camera_path",
    "close_on_surface",
    "draw_frame",
    "generate_sequence",
    "hand_frame",
    "hide_hand",
    "load_object",
    "load_textured_mesh",
    "look_at",
    "make_bottle",
    "make_mug",
    "make_printed_box",
    "mesh_distance",
    "noise_level",
    "perturb_inputs",
    "perturb_masks",
    "perturb_occluded_joints2d",
    "phase_schedule",
    "principal_axes",
    "render_frame",
    "render_scene",
    "sequence_montage",
    "smooth_noise",
    "synthesize_grasp",
    "with_mask_noise",
    "with_occluded_joints",
    "ycb_object_ids",
    "ycb_root",
]
