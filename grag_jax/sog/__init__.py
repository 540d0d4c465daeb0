"""Sum-of-Gaussians representations: image SoG (quadtree), object SoG (FPS), association."""

from ._colour import CHROMATICITY_FLOOR, COLOUR_SPACES, colour_features
from ._image import (
    ImageSoG,
    QuadtreeLeaves,
    SoGOverflowError,
    build_image_sog,
    build_image_sogs,
    quadtree_leaves,
)
from ._knn import knn_image_gaussians, project_object_sog
from ._object import (
    ObjectSoG,
    farthest_point_sampling,
    gaussian_cloud_from_mesh,
    gaussian_cloud_from_object_sog,
    object_sog_from_gaussians,
    object_sog_from_mesh,
)
from ._render import (
    draw_quadtree,
    image_sog_panel,
    rasterize_gaussians,
    rasterize_image_sog,
    render_object_sog,
)

__all__ = [
    "CHROMATICITY_FLOOR",
    "COLOUR_SPACES",
    "ImageSoG",
    "ObjectSoG",
    "QuadtreeLeaves",
    "SoGOverflowError",
    "build_image_sog",
    "build_image_sogs",
    "colour_features",
    "draw_quadtree",
    "farthest_point_sampling",
    "gaussian_cloud_from_mesh",
    "gaussian_cloud_from_object_sog",
    "image_sog_panel",
    "knn_image_gaussians",
    "object_sog_from_gaussians",
    "object_sog_from_mesh",
    "project_object_sog",
    "quadtree_leaves",
    "rasterize_gaussians",
    "rasterize_image_sog",
    "render_object_sog",
]
