"""Geometry in JAX: SO(3), rigid transforms, pinhole cameras (OpenCV convention), meshes,
self-occlusion of point sets."""

from ._camera import (
    MIN_DEPTH,
    backproject,
    make_intrinsics,
    mean_focal,
    project_camera_points,
    project_points,
    projected_radius,
)
from ._mesh import mean_edge_length, surface_samples, vertex_fans, vertex_normals
from ._rigid import compose_rigid, invert_rigid, to_homogeneous, transform_points
from ._so3 import (
    axis_angle_to_quat,
    matrix_to_quat,
    matrix_to_rotation_6d,
    quat_conjugate,
    quat_multiply,
    quat_to_axis_angle,
    quat_to_matrix,
    rotation_6d_to_matrix,
    rotation_angle_between,
    skew,
    so3_exp,
    so3_log,
)
from ._visibility import occluded_by, occluded_by_nearer

__all__ = [
    "MIN_DEPTH",
    "axis_angle_to_quat",
    "backproject",
    "compose_rigid",
    "invert_rigid",
    "make_intrinsics",
    "matrix_to_quat",
    "matrix_to_rotation_6d",
    "mean_edge_length",
    "mean_focal",
    "occluded_by",
    "occluded_by_nearer",
    "project_camera_points",
    "project_points",
    "projected_radius",
    "quat_conjugate",
    "quat_multiply",
    "quat_to_axis_angle",
    "quat_to_matrix",
    "rotation_6d_to_matrix",
    "rotation_angle_between",
    "skew",
    "so3_exp",
    "so3_log",
    "surface_samples",
    "to_homogeneous",
    "transform_points",
    "vertex_fans",
    "vertex_normals",
]
