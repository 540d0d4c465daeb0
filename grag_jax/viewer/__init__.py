"""Seeing results: a 3D viewer in the browser (viser), overlay videos and Rerun recordings.

`load_scene` gathers a sequence and its layers (tracking results, the initialisation, the
ground truth); `ViewerApp` shows them on a viser server; `write_overlay_video` draws them over
the input frames with the project's rasteriser; `write_recording` saves them for Rerun.
The browser viewer needs the ``viewer`` extra (``pip install 'grag_jax[viewer]'``).
"""

from ._app import ViewerApp, layer_key, start_server
from ._browser import HeadlessChromium, changed_pixels, chromium_path
from ._rerun import write_recording
from ._scene import (
    GT_COLOR,
    INIT_COLOR,
    OTHER_HAND_LIGHTEN,
    RESULT_COLORS,
    Layer,
    ViewerInputError,
    ViewerScene,
    add_metrics,
    layer_metrics,
    load_scene,
    other_hand_color,
    resolve_sequence,
)
from ._splats import (
    SplatAsset,
    matrix_to_quat_wxyz,
    most_opaque,
    quat_wxyz_to_matrix,
    splat_asset,
)
from ._video import (
    HAND_LABEL,
    OBJECT_LABEL,
    OTHER_HAND_LABEL,
    OVERLAY_ALPHA,
    overlay_frame,
    overlay_panel,
    write_overlay_video,
)

__all__ = [
    "GT_COLOR",
    "HAND_LABEL",
    "HeadlessChromium",
    "INIT_COLOR",
    "OBJECT_LABEL",
    "OTHER_HAND_LABEL",
    "OTHER_HAND_LIGHTEN",
    "OVERLAY_ALPHA",
    "RESULT_COLORS",
    "Layer",
    "SplatAsset",
    "ViewerApp",
    "ViewerInputError",
    "ViewerScene",
    "add_metrics",
    "changed_pixels",
    "chromium_path",
    "layer_key",
    "layer_metrics",
    "load_scene",
    "matrix_to_quat_wxyz",
    "most_opaque",
    "other_hand_color",
    "overlay_frame",
    "overlay_panel",
    "quat_wxyz_to_matrix",
    "resolve_sequence",
    "splat_asset",
    "start_server",
    "write_overlay_video",
    "write_recording",
]
