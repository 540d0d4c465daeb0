"""Per-sequence static inputs of the objective: object SoG and shape, hand model, settings.

Built once per sequence on the host from the sequence folder and the config, then reused by
every window.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ..config import GragConfig
from ..formats import SequenceReader, read_gaussian_ply
from ..hand import HandModel, hand_forward, load_hand_model
from ..objective import LossWeights, ObjectiveConfig, ObjectShape, build_object_shape
from ..sog import ObjectSoG, colour_features, object_sog_from_gaussians

__all__ = [
    "SequenceModels",
    "load_sequence_models",
    "loss_weights",
    "object_models",
    "objective_config",
    "other_hand_side",
]


@dataclasses.dataclass(frozen=True)
class SequenceModels:
    """What the objective needs of a sequence besides its per-window data."""

    object_sog: ObjectSoG
    object_shape: ObjectShape
    hand: HandModel
    hand_betas: jnp.ndarray
    other_hand: HandModel | None = None
    """The second hand's model of a two-hand sequence tracked with ``window.hands = "all"``
    (the left model for a right ``hand_side``); None: the windows model one hand."""
    other_hand_betas: jnp.ndarray | None = None


def objective_config(config: GragConfig) -> ObjectiveConfig:
    """The objective's static switches from the config's ``[terms]`` and ``[sog]`` (every
    field of ``ObjectiveConfig``; tests check the defaults agree)."""
    terms = config.terms
    return ObjectiveConfig(
        use_sog=terms.sog,
        use_silhouette=terms.silhouette,
        use_depth=terms.depth,
        use_joints2d=terms.joints2d,
        use_contact=terms.contact,
        use_smoothness=terms.smoothness,
        use_visibility_gate=terms.visibility_gate,
        anisotropic=terms.anisotropic,
        knn_mode=terms.knn_mode,
        num_neighbours=config.sog.num_neighbours,
        sog_normalisation=config.sog.normalisation,
        sog_facing=config.sog.facing,
        image_units=terms.image_units,
        contour_grid=terms.contour_grid,
        contour_offset=terms.contour_offset,
        contour_min_cell=terms.contour_min_cell,
        depth_window=terms.depth_window,
        self_occlusion=terms.self_occlusion,
        occlusion_margin=terms.occlusion_margin,
        hand_contour_grid=terms.hand_contour_grid,
        hand_outline=terms.hand_outline,
        contact_fraction=terms.contact_fraction,
        exact_contact_distance=terms.exact_contact_distance,
        frame_loop=terms.frame_loop,
        frame_devices=terms.frame_devices,
        depth_mode=terms.depth_mode,
        depth_coupling=terms.depth_coupling,
        coupling_moves_object=terms.coupling_moves_object,
        depth_rotation=terms.depth_rotation,
        depth_scale_from_object=terms.depth_scale_from_object,
        depth_slope=terms.depth_slope,
        depth_articulation=terms.depth_articulation,
        contact_moves_object=terms.contact_moves_object,
    )


def quadtree_options(config: GragConfig) -> dict:
    """The image-SoG quadtree keywords of ``preprocess_window`` from the config's ``[quadtree]``."""
    q = config.quadtree
    return dict(
        max_depth=q.max_depth,
        variance_threshold=q.variance_threshold,
        min_cell=q.min_cell,
        padding=q.padding,
        min_valid_ratio=q.min_valid_ratio,
    )


def loss_weights(config: GragConfig) -> LossWeights:
    """The objective's dynamic weights from the config's ``[weights]`` and ``[sog]``."""
    w = config.weights
    return LossWeights(
        sog=w.sog,
        silhouette=w.silhouette,
        depth=w.depth,
        joints2d=w.joints2d,
        contact=w.contact,
        smoothness=w.smoothness,
        penetration=w.penetration,
        sigma_color=config.sog.sigma_color,
        contact_margin=config.terms.contact_margin,
        rotation_smoothness=w.rotation_smoothness,
        hand_articulation_smoothness=w.hand_articulation_smoothness,
        hand_orientation_smoothness=w.hand_orientation_smoothness,
        depth_slope=w.depth_slope,
        depth_slope_clip=config.terms.depth_slope_clip,
    )


#: Voxels along the longest side of the object's SDF grid (see `build_object_shape`).
SDF_GRID_SIZE = 40
#: Every object's SDF grid is padded to this many voxels per axis, so that objects of any
#: proportions give the same array shape and never recompile the tracker (the grid spans the
#: longest side plus a margin of four voxels at each end).
SDF_GRID_DIMS = SDF_GRID_SIZE + 12


def pad_object_shape(shape: ObjectShape, dims: tuple[int, int, int]) -> ObjectShape:
    """Pad an SDF grid at its far end to ``dims`` voxels per axis.

    A padded voxel k steps beyond the last one holds the edge value plus k voxels, which is
    what the unpadded lookup returns there (clamped value plus the distance outside the
    grid) for points beyond one face; beyond an edge or corner it is the L1 instead of the
    L2 excess, an overestimate far (>= 4 voxels) outside the object, where no term looks.
    """
    sdf = np.asarray(shape.sdf, np.float64)
    if any(s > d for s, d in zip(sdf.shape, dims, strict=True)):
        raise ValueError(f"object SDF grid {sdf.shape} is larger than {dims}")
    if sdf.shape == tuple(dims):
        return shape
    voxel = float(shape.voxel)
    for axis, (size, target) in enumerate(zip(sdf.shape, dims, strict=True)):
        if target == size:
            continue
        edge = np.take(sdf, [size - 1], axis=axis)
        steps = np.arange(1, target - size + 1).reshape([-1 if a == axis else 1 for a in range(3)])
        sdf = np.concatenate([sdf, edge + voxel * steps], axis=axis)
    padded = jnp.asarray(sdf, dtype=shape.sdf.dtype)
    return eqx.tree_at(lambda s: s.sdf, shape, padded)


def world_hand(hand: HandModel, betas, pose, orient, transl, scale):
    """Posed world hand (vertices, 21 joints) for a batch of frames.

    The model is an argument, not a closed-over constant, so one compile serves every call;
    the scale is made an array first (a Python float would be a static argument of the
    program: one compile per sequence's hand scale).
    """
    scale = jnp.asarray(scale, jnp.result_type(float))
    return _posed_world_hand(hand, betas, pose, orient, transl, scale)


@eqx.filter_jit
def _posed_world_hand(hand, betas, pose, orient, transl, scale):
    return hand_forward(hand, betas, pose, orient, transl, scale)


def other_hand_side(reader: SequenceReader, config: GragConfig) -> str | None:
    """The hand the windows model besides ``meta.hand_side``: the folder's other hand when it
    holds two and ``window.hands`` is "all", else None (one hand, today's program)."""
    if config.window.hands != "all":
        return None
    others = [side for side in reader.hands if side != reader.meta.hand_side]
    return others[0] if others else None


def load_sequence_models(
    reader: SequenceReader, config: GragConfig, hand: HandModel | None = None
) -> SequenceModels:
    """Object SoG (FPS of the asset), object shape (SDF grid), hand model and betas, and the
    other hand's model and betas when the windows model two hands (`other_hand_side`)."""
    sog, shape = object_models(read_gaussian_ply(reader.gaussians_path), config)
    if hand is None:
        hand = load_hand_model(reader.meta.hand_model, reader.meta.hand_side, root=reader.root)
    dtype = jnp.result_type(float)
    betas = jnp.asarray(reader.init().hand_betas, dtype)
    other, other_betas = None, None
    side = other_hand_side(reader, config)
    if side is not None:
        other = load_hand_model(reader.meta.hand_model, side, root=reader.root)
        other_betas = jnp.asarray(reader.hand_view(side).init().hand_betas, dtype)
    return SequenceModels(
        object_sog=sog,
        object_shape=shape,
        hand=hand,
        hand_betas=betas,
        other_hand=other,
        other_hand_betas=other_betas,
    )


def object_models(cloud, config: GragConfig) -> tuple[ObjectSoG, ObjectShape]:
    """The object SoG (FPS of a Gaussian asset) and its shape (SDF grid, padded to the
    fixed grid size so every object gives the same array shapes)."""
    threshold = config.sog.opacity_threshold or None
    sog = object_sog_from_gaussians(
        cloud,
        num_gaussians=config.sog.num_object_gaussians,
        gamma=config.sog.gamma,
        opacity_threshold=threshold,
    )
    dtype = jnp.result_type(float)
    sog = ObjectSoG(
        means=jnp.asarray(sog.means, dtype),
        radii=jnp.asarray(sog.radii, dtype),
        colors=jnp.asarray(colour_features(sog.colors, config.sog.colour_space), dtype),
    )
    shape = build_object_shape(
        np.asarray(sog.means), grid_size=SDF_GRID_SIZE, dtype=np.dtype(dtype)
    )
    return sog, pad_object_shape(shape, (SDF_GRID_DIMS,) * 3)
