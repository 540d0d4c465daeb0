"""The Stage 3 objective: every term of the paper's energy as one pure, jitted function.

``stage3_objective(y, args) -> scalar`` has optimistix's signature: ``y`` holds a window's
variables (:class:`WindowVariables`), ``args`` its preprocessed data, the static models and
the dynamic weights (:class:`ObjectiveArgs`). See docs/OBJECTIVE.md.
"""

from ._config import (
    DEPTH_MODES,
    IMAGE_UNITS,
    KNN_MODES,
    SOG_NORMALISATIONS,
    LossWeights,
    ObjectiveConfig,
)
from ._contact import closest_mean, near_distance_sq, object_sdf_world, penetration
from ._data import (
    WindowData,
    pointmap_median_depths,
    preprocess_window,
    signed_distance_transform,
)
from ._depth import (
    depth_frame_loss,
    depth_residual_frame_loss,
    masked_median,
    order_statistics,
    rendered_median_depth,
)
from ._frames import FRAME_LOOPS, map_frames
from ._joints import joints2d_frame_loss
from ._neighbours import build_neighbour_table, lookup_neighbours
from ._object_shape import ObjectShape, build_object_shape, object_sdf
from ._objective import (
    TERM_NAMES,
    ObjectiveArgs,
    stage3_frame_losses,
    stage3_objective,
    stage3_objective_with_terms,
)
from ._overlap import (
    anisotropic_overlap,
    colour_kernel,
    ewa_footprint,
    isotropic_overlap,
    self_overlap,
)
from ._sampling import in_image, pixel_lookup, sample_bilinear
from ._silhouette import boundary_mean_abs, object_contour
from ._smoothness import smoothness_loss
from ._sog_term import (
    image_planes,
    project_object_gaussians,
    sog_energy,
    sog_energy_from_planes,
)
from ._variables import (
    WindowVariables,
    freeze_frames,
    hand_world,
    object_points_world,
    object_pose,
    window_parameters,
)

__all__ = [
    "FRAME_LOOPS",
    "map_frames",
    "DEPTH_MODES",
    "IMAGE_UNITS",
    "KNN_MODES",
    "SOG_NORMALISATIONS",
    "TERM_NAMES",
    "LossWeights",
    "ObjectShape",
    "ObjectiveArgs",
    "ObjectiveConfig",
    "WindowData",
    "WindowVariables",
    "anisotropic_overlap",
    "boundary_mean_abs",
    "build_neighbour_table",
    "build_object_shape",
    "colour_kernel",
    "depth_frame_loss",
    "depth_residual_frame_loss",
    "ewa_footprint",
    "freeze_frames",
    "hand_world",
    "in_image",
    "isotropic_overlap",
    "joints2d_frame_loss",
    "lookup_neighbours",
    "masked_median",
    "order_statistics",
    "closest_mean",
    "near_distance_sq",
    "object_contour",
    "object_points_world",
    "object_pose",
    "object_sdf",
    "object_sdf_world",
    "penetration",
    "pixel_lookup",
    "pointmap_median_depths",
    "preprocess_window",
    "project_object_gaussians",
    "rendered_median_depth",
    "sample_bilinear",
    "self_overlap",
    "signed_distance_transform",
    "smoothness_loss",
    "sog_energy",
    "sog_energy_from_planes",
    "image_planes",
    "stage3_frame_losses",
    "stage3_objective",
    "stage3_objective_with_terms",
    "window_parameters",
]
