"""The Stage 3 objective: every term of the paper's energy as one pure, jitted function.

``stage3_objective(y, args) -> scalar`` has optimistix's signature: ``y`` holds a window's
variables (:class:`WindowVariables`), ``args`` its preprocessed data, the static models and
the dynamic weights (:class:`ObjectiveArgs`). See docs/OBJECTIVE.md.

The public face:

- The objective: `stage3_objective` (the scalar), `stage3_objective_with_terms` (and each
  weighted term, named as in `TERM_NAMES`), `stage3_frame_losses` (the data terms per
  frame) and `stage3_frame_smoothness` (the smoothness terms each frame takes part in).
- Its arguments: `ObjectiveArgs`; `ObjectiveConfig` (static switches) and `LossWeights`
  (dynamic weights); `WindowVariables` (what is optimised) and `window_parameters` (them,
  from a window's initial estimates); `HandVariables` and `HandData`, the second hand of a
  two-hand window (docs/OBJECTIVE.md, "Two hands").
- A window's data: `WindowData`, built by `preprocess_window` from a window's frames, with
  `signed_distance_transform`, `pointmap_median_depths` and `build_neighbour_table` for
  callers that assemble it themselves (the online tracker).
- The object's shape for contact and penetration: `ObjectShape`, `build_object_shape`,
  `object_sdf`.
- The object silhouette's boundary: `object_outline` (which projected Gaussians the term
  compares with the mask, and how far inside the footprint's outline each lies),
  `outline_cell_floor` (the smallest footprint cell, from the Gaussians' image size) and
  `outline_offset` (the outline's signed distance from the mask boundary there), for
  diagnostics such as `benchmarks/contour_offsets.py`.
- The hand silhouette's boundary: `hand_outline` (which vertices the term compares with the
  mask, by one of `HAND_OUTLINES`), `fan_outline` (whether a vertex's own projected fan
  leaves a gap around it), `outline_exposed` (whether it lies on the outline of the whole
  projected mesh) and `hand_covered` (which vertices a nearer part of the hand covers, the
  depth term's test).
- Posing: `object_pose` (per-frame rotation, translation, scale), `hand_world` (world joints
  and vertices).
- The paper's SoG energy on its own: `sog_energy` (E_t of one frame) and `isotropic_overlap`
  (the closed-form overlap of two isotropic Gaussians).

- `in_image`: whether a pixel position lies in the image, the terms' rule (``round(uv)`` is
  a pixel), which the tracker's test of what a frame shows of a hand shares.

Everything else (the per-frame pieces of each term, sampling, order statistics) is private.
"""

from ._config import HAND_OUTLINES, LossWeights, ObjectiveConfig
from ._data import (
    HandData,
    WindowData,
    pointmap_median_depths,
    preprocess_window,
    signed_distance_transform,
)
from ._neighbours import build_neighbour_table
from ._object_shape import ObjectShape, build_object_shape, object_sdf
from ._objective import (
    TERM_NAMES,
    ObjectiveArgs,
    hand_covered,
    stage3_frame_losses,
    stage3_frame_smoothness,
    stage3_objective,
    stage3_objective_with_terms,
)
from ._overlap import isotropic_overlap
from ._sampling import in_image
from ._silhouette import (
    fan_outline,
    hand_outline,
    object_outline,
    outline_cell_floor,
    outline_exposed,
    outline_offset,
)
from ._sog_term import sog_energy
from ._variables import HandVariables, WindowVariables, hand_world, object_pose, window_parameters

__all__ = [
    "HAND_OUTLINES",
    "TERM_NAMES",
    "HandData",
    "HandVariables",
    "LossWeights",
    "ObjectShape",
    "ObjectiveArgs",
    "ObjectiveConfig",
    "WindowData",
    "WindowVariables",
    "build_neighbour_table",
    "build_object_shape",
    "fan_outline",
    "hand_covered",
    "hand_outline",
    "hand_world",
    "in_image",
    "isotropic_overlap",
    "object_outline",
    "outline_cell_floor",
    "outline_exposed",
    "object_pose",
    "outline_offset",
    "object_sdf",
    "pointmap_median_depths",
    "preprocess_window",
    "signed_distance_transform",
    "sog_energy",
    "stage3_frame_losses",
    "stage3_frame_smoothness",
    "stage3_objective",
    "stage3_objective_with_terms",
    "window_parameters",
]
