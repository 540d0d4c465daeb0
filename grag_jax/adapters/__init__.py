"""Adapters from upstream tools to the sequence format (``grag-jax import``).

Per source, each with its conventions stated in its module:

* frames: `read_frames` (video via OpenCV or an image folder, nearest-timestamp resampling);
* masks: `read_mask_folder` (binary PNGs), `read_label_masks` / `read_label_hand_masks`
  (HOLD label images, one hand or both);
* Depth Anything 3: `read_da3`, `rescale_intrinsics`, `depth_to_pointmap`;
* Dyn-HaMR: `read_dynhamr` / `read_dynhamr_hands` (MANO world trajectory of one hand or of
  each hand, flat-hand convention, cameras);
* SAM 3D Objects: `read_sam3d_poses`, `pytorch3d_layout_to_opencv`;
* HOLD: `read_hold_build` (images, labels, IDR-style cameras, MANO and object poses; one
  hand or both of a bimanual build).

`import_sequence` and `import_hold` assemble a complete sequence folder, of one hand or
(``hands="both"``) of two.
"""

from ._assemble import gaussians_from_points, import_hold, import_sequence, project_hand_joints
from ._da3 import Da3Result, da3_depth_at, depth_to_pointmap, read_da3, rescale_intrinsics
from ._dynhamr import DynHamrTrack, read_dynhamr, read_dynhamr_hands
from ._frames import (
    AdapterError,
    FrameSource,
    align_to_frames,
    list_images,
    read_frames,
    resample_indices,
    resize_nearest,
)
from ._hold import HoldBuild, HoldHand, read_hold_build
from ._masks import read_label_hand_masks, read_label_masks, read_mask_folder
from ._rigid import (
    camera_change,
    decompose_projection,
    rotation_matrix,
    rotation_vector,
    transform_mano,
)
from ._sam3d import (
    PYTORCH3D_TO_OPENCV,
    Sam3dPoses,
    object_pose_to_world,
    pytorch3d_layout_to_opencv,
    read_sam3d_poses,
    sam3d_world_trajectory,
)

__all__ = [
    "PYTORCH3D_TO_OPENCV",
    "AdapterError",
    "Da3Result",
    "DynHamrTrack",
    "FrameSource",
    "HoldBuild",
    "HoldHand",
    "Sam3dPoses",
    "align_to_frames",
    "camera_change",
    "da3_depth_at",
    "decompose_projection",
    "depth_to_pointmap",
    "gaussians_from_points",
    "import_hold",
    "import_sequence",
    "list_images",
    "object_pose_to_world",
    "project_hand_joints",
    "pytorch3d_layout_to_opencv",
    "read_da3",
    "read_dynhamr",
    "read_dynhamr_hands",
    "read_frames",
    "read_hold_build",
    "read_label_hand_masks",
    "read_label_masks",
    "read_mask_folder",
    "read_sam3d_poses",
    "resample_indices",
    "rescale_intrinsics",
    "resize_nearest",
    "rotation_matrix",
    "rotation_vector",
    "sam3d_world_trajectory",
    "transform_mano",
]
