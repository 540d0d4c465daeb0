"""The Stage 3 objective of one window: a pure, differentiable ``fn(y, args) -> scalar``.

    f(y) = sum_t valid_t [ -lambda_sog E_t + lambda_sil L_sil,t + lambda_depth L_depth,t
                           + lambda_j2d L_j2d,t + lambda_contact L_contact,t ]
           + lambda_smooth L_smooth

(paper eq. 1 with lambda_sog in front of E_t as in the paper's weight table). ``y`` is a
:class:`WindowVariables`, ``args`` an :class:`ObjectiveArgs` bundling the window's data, the
static models and the dynamic :class:`LossWeights`; its ``config`` is static, so every term
switch is a compile-time choice and every weight a runtime value. The signature is
optimistix's, and ``eqx.filter_value_and_grad(stage3_objective)(y, args)`` is the intended
use; both arguments may carry a leading window axis under ``jax.vmap``.

A two-hand window (``other_hand`` set in the variables, the data and the model arguments)
adds the second hand's terms, computed by the same per-hand function as the tracked hand's,
and the hands' mutual penetration (docs/OBJECTIVE.md, "Two hands"); a single-hand window
compiles the program it always did.
"""

from __future__ import annotations

import dataclasses
import functools

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float

from ..geometry import (
    MIN_DEPTH,
    mean_edge_length,
    mean_focal,
    occluded_by,
    project_points,
    surface_samples,
    transform_points,
    vertex_normals,
)
from ..hand import HandModel, HandOutput, hand_capsules, hand_sdf
from ..sog import ObjectSoG
from ._config import LossWeights, ObjectiveConfig
from ._contact import (
    beyond_margin_sq,
    closest_mean,
    near_distance_sq,
    object_sdf_world,
    penetration,
)
from ._data import HandData, WindowData
from ._depth import (
    depth_frame_loss,
    depth_residual_frame_loss,
    depth_slope_energy,
    median_indices,
    rendered_median_depth,
)
from ._frames import map_frames, resolve_frame_loop, split_frames
from ._joints import joints2d_frame_loss
from ._object_shape import ObjectShape
from ._sampling import in_image, pixel_lookup
from ._silhouette import boundary_mean_abs, hand_outline, object_outline, outline_cell_floor
from ._smoothness import (
    hand_pose_smoothness,
    hand_pose_smoothness_by_frame,
    smoothness_by_frame,
    smoothness_loss,
    translation_smoothness,
    translation_smoothness_by_frame,
)
from ._sog_term import (
    image_planes,
    project_object_gaussians,
    sog_energy_from_planes,
    sog_neighbours,
)
from ._variables import (
    HandVariables,
    WindowVariables,
    freeze_frames,
    hand_rotations,
    hand_world,
    object_points_world,
    object_pose,
)

__all__ = [
    "TERM_NAMES",
    "ObjectiveArgs",
    "stage3_frame_losses",
    "stage3_frame_smoothness",
    "stage3_objective",
    "stage3_objective_with_terms",
]

#: Keys of the per-term breakdown, in the paper's order.
TERM_NAMES = ("sog", "silhouette", "depth", "joints2d", "contact", "smoothness")


class ObjectiveArgs(eqx.Module):
    """Everything the objective reads besides y. Only ``config`` is static."""

    data: WindowData
    object_sog: ObjectSoG
    object_shape: ObjectShape
    hand: HandModel
    hand_betas: Float[Array, " 10"]
    weights: LossWeights = eqx.field(default_factory=LossWeights)
    config: ObjectiveConfig = eqx.field(static=True, default_factory=ObjectiveConfig)
    # The second hand of a two-hand window: its model (the left one for a left hand) and
    # shape; None with one hand.
    other_hand_model: HandModel | None = None
    other_hand_betas: Float[Array, " 10"] | None = None

    def replace(self, **changes) -> ObjectiveArgs:
        """A copy with some fields replaced (also the static ``config``)."""
        return dataclasses.replace(self, **changes)


#: Steps per edge of the hand's occluding samples (`surface_samples`): their spacing is a
#: third of an edge, so the z-buffer spreads a finger by about 1/3 of an edge past its
#: outline, not a whole edge (which hid about two thirds of the hand's front-facing vertices
#: at the truth, most of them seen, and left the depth median to the outline's pixels).
HAND_OCCLUSION_LEVEL = 3


def _covered_by_own_shape(uv, z, occ_uv, occ_z, occ_ok, spacing, focal, margin: float) -> Array:
    """The points a nearer part of their own shape covers (`occluded_by`), with the
    occluders' sample ``spacing`` (metres) seen in pixels at their mean depth (a shallow
    shape)."""
    z_held = jax.lax.stop_gradient(occ_z)
    count = jnp.maximum(jnp.sum(occ_ok), 1).astype(z.dtype)
    mean_z = jnp.maximum(jnp.sum(jnp.where(occ_ok, z_held, 0.0)) / count, MIN_DEPTH)
    return occluded_by(uv, z, occ_uv, occ_z, occ_ok, focal * spacing / mean_z, margin)


@functools.lru_cache(maxsize=8)
def _hand_sample_topology(faces_frozen) -> tuple:
    """`surface_samples` of a hand model's static faces, built once per model."""
    return surface_samples(faces_frozen.array, HAND_OCCLUSION_LEVEL)


def _hand_occluders(verts, hand: HandModel, intrinsics, rotation_wc, translation_wc):
    """The posed hand's surface samples seen from the camera (no gradient): pixels, depths,
    in front of the camera, and their spacing in metres."""
    held = jax.lax.stop_gradient(verts)
    idx, w = _hand_sample_topology(hand.faces_frozen)
    samples = jnp.einsum("sk,skd->sd", jnp.asarray(w, held.dtype), held[jnp.asarray(idx)])
    uv, z, in_front = project_points(intrinsics, rotation_wc, translation_wc, samples)
    spacing = mean_edge_length(held, hand.faces) / HAND_OCCLUSION_LEVEL
    return uv, z, in_front, spacing


def hand_covered(
    vertices: Float[ArrayLike, "V 3"],
    uv: Float[ArrayLike, "V 2"],
    z: Float[ArrayLike, " V"],
    hand: HandModel,
    intrinsics: Float[ArrayLike, "3 3"],
    rotation_wc: Float[ArrayLike, "3 3"],
    translation_wc: Float[ArrayLike, " 3"],
    margin: float,
) -> Bool[Array, " V"]:
    """Which of one frame's posed hand vertices (projected to ``uv`` at depth ``z``) a part
    of the hand nearer by more than ``margin`` metres covers (no gradient): a z-buffer of the
    hand's surface samples (`grag_jax.geometry.occluded_by`). The depth term's test of which
    vertices the depth map sees; public for diagnostics."""
    return _covered_by_own_shape(
        uv,
        z,
        *_hand_occluders(vertices, hand, intrinsics, rotation_wc, translation_wc),
        mean_focal(intrinsics),
        margin,
    )


def _hand_frame_terms(
    cfg: ObjectiveConfig, hand_vars, hd: HandData, obj_view, d, hand: HandModel, weights, cover
) -> tuple[dict[str, Array], object]:
    """Unweighted values of one hand's data terms in one frame (a dict of scalars).

    Both hands of a window run this one function, each with its own model and data:
    ``hand_vars`` = (vertices, joints, held-form translation shift), ``hd`` the hand's
    `HandData` of this frame (the tracked hand's taken from `WindowData`), ``obj_view`` what
    the terms read of the object (its depth inputs, its contact pose, and whether the object
    enters the depth term itself: only with the tracked hand), ``cover`` the other hand's
    signed distance map and presence (None: no other hand), whose mask may hide this hand's
    contour. ``"silhouette"`` is the hand's half of the term, ``"depth"`` the hand's depth
    term and its coupling with the object, ``"contact"`` its contact and penetration (gated by
    its own flag). Returns the terms and the hand's capsules (None without the contact
    term), for the hand-hand penetration.
    """
    verts, joints, hand_shift = hand_vars
    object_depth, (rot, trans, scale, pts), with_object, shape, depth_scale = obj_view
    object_read = _object_depth_scale(cfg, depth_scale)
    caps = None
    height, width = d.object_sdt.shape
    out = {}
    if cfg.use_silhouette or cfg.use_depth:
        uvh, zh, fronth = project_points(d.intrinsics, d.rotation_wc, d.translation_wc, verts)
        insideh = in_image(uvh, height, width)
        obj_occ = insideh & (pixel_lookup(d.object_sdt, uvh) < 0)
    if cfg.use_silhouette:
        # Contour-generator vertices include inner contours (a finger over the palm); keeping
        # those on the outline of the projected vertex footprint leaves the outer silhouette,
        # and (`terms.hand_outline`) those on the outline of the whole projected hand.
        keep = insideh & hand_outline(
            verts,
            uvh,
            fronth,
            hand,
            d.rotation_wc,
            d.translation_wc,
            cfg.hand_contour_grid,
            mode=cfg.hand_outline,
        )
        if cfg.use_visibility_gate:
            keep = keep & ~obj_occ
            if cover is not None:
                # The other hand may cover this one: its contour there is not this hand's.
                cover_sdt, cover_present = cover
                keep = keep & ~(insideh & (pixel_lookup(cover_sdt, uvh) < 0) & cover_present)
        l_hand = boundary_mean_abs(hd.hand_sdt, uvh, keep.astype(uvh.dtype))
        out["silhouette"] = jnp.where(hd.mask_pixels > 0, l_hand, 0.0)
    if cfg.use_depth:
        camh = transform_points(d.rotation_wc, d.translation_wc, jax.lax.stop_gradient(verts))
        # Normals for the front-facing test only: no gradient.
        nh = vertex_normals(jax.lax.stop_gradient(verts), hand.faces) @ d.rotation_wc.T
        facingh = jnp.sum(nh * camh, axis=-1) < 0
        hand_in_mask = insideh & (pixel_lookup(hd.hand_sdt, uvh) < 0)
        hand_seen = fronth & facingh & hand_in_mask
        if cfg.self_occlusion:
            # A point under a nearer part of its own shape (a finger behind a finger) reads
            # that part's depth in the map: leave it out.
            hand_seen = hand_seen & ~hand_covered(
                verts,
                uvh,
                zh,
                hand,
                d.intrinsics,
                d.rotation_wc,
                d.translation_wc,
                cfg.occlusion_margin,
            )
        # The flags gate the coupling unless it is switched off (then no contact frame).
        coupling = hd.contact if cfg.depth_coupling else jnp.zeros_like(hd.contact)
        if cfg.depth_mode == "paper":
            z_o, has_o, pm_object, pm_object_valid = object_depth
            z_h, has_h = rendered_median_depth(zh, fronth & facingh, hand_in_mask)
            out["depth"] = depth_frame_loss(
                z_o,
                has_o,
                z_h,
                has_h,
                jnp.stack([pm_object, hd.depth_median]),
                jnp.stack([pm_object_valid, hd.depth_valid]),
                coupling,
                depth_scale,
                with_object=with_object,
                object_depth_scale=object_read,
                coupling_moves_object=cfg.coupling_moves_object,
            )
        else:
            z_depth, d_object, object_seen, object_median = object_depth
            uvh_depth, zh_depth = uvh, zh
            if not cfg.depth_articulation:
                # The same vertices, moved only by the translation: the term moves the hand
                # along the ray, but the finger holding its median vertex does not bend.
                held = jax.lax.stop_gradient(verts) + hand_shift
                uvh_depth, zh_depth, _ = project_points(
                    d.intrinsics, d.rotation_wc, d.translation_wc, held
                )
            out["depth"] = depth_residual_frame_loss(
                z_depth,
                d_object,
                object_seen,
                zh_depth,
                pixel_lookup(d.depth_map, uvh_depth),
                hand_seen,
                coupling,
                cfg.depth_window,
                depth_scale,
                with_object=with_object,
                object_median=object_median,
                object_depth_scale=object_read,
                coupling_moves_object=cfg.coupling_moves_object,
            )
    if cfg.use_joints2d:
        out["joints2d"] = joints2d_frame_loss(
            joints, d.intrinsics, d.rotation_wc, d.translation_wc, hd.joints2d, hd.joints2d_conf
        )
    if cfg.use_contact:
        ids = hand.contact_ids
        if len(ids) == 0:
            near = jnp.zeros((), pts.dtype)
        else:
            zone = verts[jnp.asarray(ids)]
            if cfg.exact_contact_distance:
                d2 = near_distance_sq(zone, pts, trans)
            else:
                d2 = object_sdf_world(shape, rot, trans, scale, zone) ** 2
            near = closest_mean(beyond_margin_sq(d2, weights.contact_margin), cfg.contact_fraction)
        pen_hand = penetration(object_sdf_world(shape, rot, trans, scale, verts))
        caps = hand_capsules(hand, HandOutput(vertices=verts, joints=joints))
        pen_obj = penetration(hand_sdf(caps, pts))
        out["contact"] = hd.contact * (near + weights.penetration * (pen_hand + pen_obj))
    return out, caps


def hand_hand_penetration(verts_a, caps_a, verts_b, caps_b) -> Array:
    """``mean_v max(0, -phi_B(v))^2`` of hand A's vertices in hand B's capsules plus the same
    for B in A (metres^2): two hands never interpenetrate."""
    return penetration(hand_sdf(caps_b, verts_a)) + penetration(hand_sdf(caps_a, verts_b))


def _main_hand_data(d: WindowData) -> HandData:
    """The tracked hand's arrays of one frame in `HandData` form."""
    return HandData(
        hand_sdt=d.hand_sdt,
        mask_pixels=d.mask_pixels[1],
        depth_median=d.depth_median[1],
        depth_valid=d.depth_valid[1],
        joints2d=d.joints2d,
        joints2d_conf=d.joints2d_conf,
        contact=d.contact,
        orient_ref=d.hand_orient_ref,
        present=jnp.ones((), bool),
    )


def _object_depth_scale(cfg: ObjectiveConfig, depth_scale):
    """The depth map's scale as the object's depth residuals read it: with its derivative
    (``cfg.depth_scale_from_object``, the default) or without, so that the hand alone sets
    it (the object's free size fits the map at any scale, and its residuals would pass only
    its own initialisation error to the scale; docs/OBJECTIVE.md "The depth map's scale")."""
    return depth_scale if cfg.depth_scale_from_object else jax.lax.stop_gradient(depth_scale)


def _frame_terms(cfg: ObjectiveConfig, variables, frame_data, shared) -> dict[str, Array]:
    """Unweighted values of one frame's data terms (a dict of scalars).

    The object's terms, then each hand's (`_hand_frame_terms`; the second hand's only in a
    two-hand window, where it is present) and, with two hands present, their penetration.
    """
    rot, trans, scale, pts, verts, joints, hand_shift, depth_scale, other_vars = variables
    d, planes, neighbours = frame_data
    sog, shape, hand, weights, other_model = shared
    other = d.other_hand
    height, width = d.object_sdt.shape
    need_object_view = cfg.use_sog or cfg.use_silhouette or cfg.use_depth
    out = {}
    if need_object_view:
        uv, footprint, z, in_front = project_object_gaussians(
            pts,
            scale * sog.radii,
            d.intrinsics,
            d.rotation_wc,
            d.translation_wc,
            anisotropic=cfg.anisotropic and cfg.use_sog,
        )
        inside = in_image(uv, height, width)
        # Hidden by a hand: the tracked one or, in a two-hand sequence, the other.
        hand_occ = inside & pixel_lookup(d.occluder_mask, uv)
        gate = in_front & ~hand_occ if cfg.use_visibility_gate else in_front
        if cfg.use_sog or cfg.use_depth:
            cam = transform_points(d.rotation_wc, d.translation_wc, pts)
            normals = jax.lax.stop_gradient(shape.normals @ (d.rotation_wc @ rot).T)
            facing = jnp.sum(normals * jax.lax.stop_gradient(cam), axis=-1) < 0
    if cfg.use_sog:
        energy, e_self = sog_energy_from_planes(
            uv,
            footprint,
            gate & facing if cfg.sog_facing else gate,
            sog.colors,
            planes,
            weights.sigma_color,
            neighbour_table=d.neighbour_table if cfg.knn_mode == "table" else None,
            neighbour_cell=d.neighbour_cell,
            num_neighbours=cfg.num_neighbours,
            anisotropic=cfg.anisotropic,
            neighbours=neighbours,
        )
        if cfg.sog_normalisation == "self":
            energy = jnp.where(e_self > 0, energy / jnp.maximum(e_self, 1e-12), 0.0)
        elif cfg.sog_normalisation == "count":
            count = jnp.sum(planes[2] > 0).astype(energy.dtype)
            energy = jnp.where(e_self > 0, energy * count / jnp.maximum(e_self, 1e-12), 0.0)
        out["sog"] = energy
    object_depth = None
    if cfg.use_depth:
        obj_in_mask = inside & (pixel_lookup(d.object_sdt, uv) < 0)
        object_seen = gate & facing & obj_in_mask
        if cfg.self_occlusion:
            # A mug's far inner wall reads its near wall's depth in the map: leave it out.
            # The object's Gaussians overlap their neighbours: their radius is the spacing.
            object_spacing = jax.lax.stop_gradient(scale * jnp.mean(sog.radii))
            object_seen = object_seen & ~_covered_by_own_shape(
                uv,
                z,
                uv,
                z,
                in_front,
                object_spacing,
                mean_focal(d.intrinsics),
                cfg.occlusion_margin,
            )
        seen_depth = pixel_lookup(d.depth_map, uv)
        object_median = None
        if cfg.depth_slope:
            if cfg.depth_mode != "paper":
                # The slope's centre and the depth term's object residual are one median of
                # the same residuals: search for it once.
                object_median = median_indices(
                    cam[..., 2] - depth_scale * seen_depth, object_seen & (seen_depth > 0)
                )
            # The object's tilt against the depth map, which the medians below do not see.
            object_slope = depth_slope_energy(
                cam[..., 2],
                seen_depth,
                object_seen,
                cam[..., :2],
                _object_depth_scale(cfg, depth_scale),
                weights.depth_slope_clip,
                median=object_median,
            )
        z_depth = z
        if not cfg.depth_rotation:
            # The same depths with the rotation held: the term moves the object along the
            # ray and scales it, but the lever arm of its median point does not turn it.
            held = transform_points(jax.lax.stop_gradient(rot), trans, scale * sog.means)
            z_depth = transform_points(d.rotation_wc, d.translation_wc, held)[..., 2]
        if cfg.depth_mode == "paper":
            z_o, has_o = rendered_median_depth(z_depth, gate & facing, obj_in_mask)
            object_depth = (z_o, has_o, d.depth_median[0], d.depth_valid[0])
        else:
            object_depth = (z_depth, seen_depth, object_seen, object_median)
    contact_pose = (rot, trans, scale, pts)
    if cfg.use_contact and not cfg.contact_moves_object:
        # The object held in this term: contact and penetration move the hand only.
        contact_pose = jax.lax.stop_gradient(contact_pose)
    view = lambda with_object: (object_depth, contact_pose, with_object, shape, depth_scale)
    cover = None if other is None else (other.hand_sdt, other.present)
    main, main_caps = _hand_frame_terms(
        cfg, (verts, joints, hand_shift), _main_hand_data(d), view(True), d, hand, weights, cover
    )
    second = {}
    if other is not None:
        second, second_caps = _hand_frame_terms(
            cfg, other_vars, other, view(False), d, other_model, weights, (d.hand_sdt, True)
        )
        # A missing hand's frame contributes nothing (its variables are at a safe pose).
        second = {name: jnp.where(other.present, v, 0.0) for name, v in second.items()}
    if cfg.use_silhouette:
        # 0 (contour_min_cell = 0) leaves the grid's own cells.
        min_cell = outline_cell_floor(
            d.intrinsics, z, in_front, scale * jnp.mean(sog.radii), cfg.contour_min_cell
        )
        contour, depth = object_outline(
            uv,
            in_front,
            d.occluder_mask,
            cfg.contour_grid,
            offset=cfg.contour_offset,
            visibility_gate=cfg.use_visibility_gate,
            min_cell=min_cell,
        )
        l_obj = boundary_mean_abs(d.object_sdt, uv, contour.astype(uv.dtype), depth)
        out["silhouette"] = jnp.where(d.mask_pixels[0] > 0, l_obj, 0.0) + main["silhouette"]
    if cfg.use_depth:
        out["depth"] = main["depth"]
        if cfg.depth_slope:
            out["depth"] = out["depth"] + weights.depth_slope * object_slope
    if cfg.use_joints2d:
        out["joints2d"] = main["joints2d"]
    for name, value in second.items():
        # Each term's value sums both hands (the contact term's is added below).
        if name != "contact":
            out[name] = out[name] + value
    if cfg.image_units == "normalised":
        # Normalised image coordinates: distances / W, squared residuals / W^2.
        if "silhouette" in out:
            out["silhouette"] = out["silhouette"] / width
        if "joints2d" in out:
            out["joints2d"] = out["joints2d"] / (width * width)
    if cfg.use_contact:
        out["contact"] = main["contact"]
        if other is not None:
            # Two hands never interpenetrate: not gated by the contact flags.
            both = hand_hand_penetration(verts, main_caps, other_vars[0], second_caps)
            pair = jnp.where(other.present, weights.penetration * both, 0.0)
            out["contact"] = out["contact"] + second["contact"] + pair
    return out


#: Weight of each data term in the total (the SoG energy is maximised, so it enters negated).
_TERM_WEIGHTS = {
    "sog": lambda w: -w.sog,
    "silhouette": lambda w: w.silhouette,
    "depth": lambda w: w.depth,
    "joints2d": lambda w: w.joints2d,
    "contact": lambda w: w.contact,
}


def _frame_loss(cfg: ObjectiveConfig, variables, frame_data, shared):
    """One frame's weighted data terms: ``(their sum, the dict)``, 0 for an invalid frame."""
    weights = shared[3]
    valid = frame_data[0].valid.astype(variables[3].dtype)
    weighted = {
        name: valid * _TERM_WEIGHTS[name](weights) * value
        for name, value in _frame_terms(cfg, variables, frame_data, shared).items()
    }
    return sum(weighted.values(), jnp.zeros((), valid.dtype)), weighted


def _window_neighbours(cfg: ObjectiveConfig, d: WindowData, planes, pts, object_colors):
    """Every frame's SoG neighbour lists and colour distances, before the per-frame pass."""

    def one(xs):
        frame, frame_planes, frame_pts = xs
        uv = project_points(frame.intrinsics, frame.rotation_wc, frame.translation_wc, frame_pts)[0]
        return sog_neighbours(
            uv, object_colors, frame_planes, frame.neighbour_table, frame.neighbour_cell
        )

    xs = jax.lax.stop_gradient((d, planes, pts))
    if resolve_frame_loop(cfg.frame_loop) == "map":
        return jax.lax.map(one, xs)
    return jax.vmap(one)(xs)


def _other_hand(y: WindowVariables, args: ObjectiveArgs):
    """The second hand's variables with a safe pose in the frames where it is missing, and
    its reference orientations; None in a single-hand window.

    A missing hand's frames take the rest pose at the tracked hand's place (no gradient), so
    every term computed for them is finite and their zero weight gives a zero gradient, also
    to the shared scale and the object, whatever the variables hold there.
    """
    d = args.data
    if (y.other_hand is None) != (d.other_hand is None) or (
        d.other_hand is not None and args.other_hand_model is None
    ):
        raise ValueError(
            "two-hand objective: WindowVariables.other_hand, WindowData.other_hand and "
            "ObjectiveArgs.other_hand_model must all be given or all be None"
        )
    if y.other_hand is None:
        return None
    h, present = y.other_hand, d.other_hand.present[:, None]
    safe = HandVariables(
        pose=jnp.where(present, h.pose, 0.0),
        orient=jnp.where(present, h.orient, 0.0),
        translation=jnp.where(present, h.translation, jax.lax.stop_gradient(y.hand_translation)),
        scale=h.scale,
    )
    return safe, jnp.where(present, d.other_hand.orient_ref, d.hand_orient_ref)


def _other_betas(args: ObjectiveArgs):
    if args.other_hand_betas is None:
        return jnp.zeros_like(args.hand_betas)
    return args.other_hand_betas


def _window_pass(y: WindowVariables, args: ObjectiveArgs):
    """Per-frame weighted data loss [T], per-frame weighted terms, the posed window and the
    second hand's (safe) variables, None with one hand."""
    cfg, d, w = args.config, args.data, args.weights
    y = freeze_frames(y, d.frozen)
    other = _other_hand(y, args)
    rot, trans, scale = object_pose(y, d.object_rotation_ref)
    pts = object_points_world(rot, trans, scale, args.object_sog.means)
    need_hand = cfg.use_silhouette or cfg.use_depth or cfg.use_joints2d or cfg.use_contact
    if need_hand:
        verts, joints = hand_world(y, d.hand_orient_ref, args.hand, args.hand_betas)
    else:
        t = d.valid.shape[0]
        verts = jnp.zeros((t, 1, 3), pts.dtype)
        joints = jnp.zeros((t, 21, 3), pts.dtype)
    # Held form of the depth term: only the hand's translation carries a derivative there.
    hand_shift = None
    if need_hand and not cfg.depth_articulation:
        hand_shift = y.hand_translation - jax.lax.stop_gradient(y.hand_translation)
    other_vars = None
    if other is not None:
        other_vars = (verts, joints, None)
        if need_hand:
            oh, ref = other
            other_verts, other_joints = hand_world(
                oh, ref, args.other_hand_model, _other_betas(args)
            )
            other_shift = None
            if not cfg.depth_articulation:
                other_shift = oh.translation - jax.lax.stop_gradient(oh.translation)
            other_vars = (other_verts, other_joints, other_shift)
    variables = (
        rot,
        trans,
        jnp.broadcast_to(scale, d.valid.shape),
        pts,
        verts,
        joints,
        hand_shift,
        jnp.broadcast_to(y.depth_scale, d.valid.shape),
        other_vars,
    )
    shared = (args.object_sog, args.object_shape, args.hand, w, args.other_hand_model)
    img = d.image_sog
    planes = image_planes(img.means, img.sigmas, img.colors, img.valid)
    per_frame, weighted = split_frames(
        functools.partial(_frames_pass, cfg),
        (variables, d, planes),
        shared,
        devices=cfg.frame_devices,
    )
    return per_frame, weighted, (y, rot, trans), other


def _frames_pass(cfg: ObjectiveConfig, variables, d: WindowData, planes, shared):
    """The data terms of a block of frames: per-frame weighted loss and the weighted terms."""
    neighbours = None
    if cfg.use_sog and cfg.knn_mode == "table":
        neighbours = _window_neighbours(cfg, d, planes, variables[3], shared[0].colors)
    return map_frames(
        functools.partial(_frame_loss, cfg),
        variables,
        (d, planes, neighbours),
        shared,
        loop=cfg.frame_loop,
    )


def stage3_objective_with_terms(
    y: WindowVariables, args: ObjectiveArgs
) -> tuple[Float[Array, ""], dict[str, Float[Array, ""]]]:
    """Total objective and its weighted terms (``TERM_NAMES``; 0 for switched-off terms).

    ``terms["sog"]`` is ``-lambda_sog sum_t E_t`` (negative: the energy is maximised). The
    terms are for logging and carry no derivative (like the auxiliary output of
    ``jax.value_and_grad(..., has_aux=True)``); the derivative of one term is that of the
    total with the other weights set to 0. The data terms are evaluated frame by frame with
    their gradient in the same pass (``_frames.map_frames``), the smoothness term over the
    whole window.
    """
    cfg, d, w = args.config, args.data, args.weights
    per_frame, weighted, (y, rot, trans), other = _window_pass(y, args)
    zero = jnp.zeros((), per_frame.dtype)
    terms = {name: jnp.sum(weighted[name]) if name in weighted else zero for name in TERM_NAMES}
    if cfg.use_smoothness:
        smooth = smoothness_loss(y.hand_translation, trans, rot, d.valid, w.rotation_smoothness)
        smooth = smooth + _hand_poses_smoothness(y, d, w, other, hand_pose_smoothness)
        if other is not None:
            # The second hand's translation, over the valid frames where it is present.
            present = d.valid & d.other_hand.present
            smooth = smooth + translation_smoothness(other[0].translation, present)
        smooth = w.smoothness * smooth
    else:
        smooth = zero
    terms["smoothness"] = jax.lax.stop_gradient(smooth)
    return jnp.sum(per_frame) + smooth, terms


def _hand_poses_smoothness(y: WindowVariables, d: WindowData, w: LossWeights, other, term):
    """The hand pose smoothness (`hand_pose_smoothness` or its per-frame form ``term``) of the
    tracked hand over the valid frames, plus the second hand's where it is present."""
    out = term(
        y.hand_pose,
        hand_rotations(y.main_hand, d.hand_orient_ref),
        d.valid,
        w.hand_articulation_smoothness,
        w.hand_orientation_smoothness,
    )
    if other is not None:
        safe, ref = other
        out = out + term(
            safe.pose,
            hand_rotations(safe, ref),
            d.valid & d.other_hand.present,
            w.hand_articulation_smoothness,
            w.hand_orientation_smoothness,
        )
    return out


def stage3_frame_losses(y: WindowVariables, args: ObjectiveArgs) -> Float[Array, " T"]:
    """Each frame's weighted data terms (the objective without smoothness, per frame).

    Frames are independent in the data terms, so this is how candidate poses of single frames
    are judged by the objective itself (``tracker``'s pose candidates). 0 for invalid frames.
    """
    return _window_pass(y, args)[0]


def stage3_frame_smoothness(y: WindowVariables, args: ObjectiveArgs) -> Float[Array, " T"]:
    """Per frame, the weighted smoothness terms it takes part in (`smoothness_by_frame`;
    zeros with the term off).

    With `stage3_frame_losses` it is what changing one frame's pose alone changes in the
    objective (the second differences around it): a single frame's candidate poses are
    judged by both, so a flip that the image terms cannot tell apart pays for its turn away
    from the neighbours as the solve would.
    """
    cfg, d, w = args.config, args.data, args.weights
    if not cfg.use_smoothness:
        return jnp.zeros(d.valid.shape, jnp.result_type(float))
    y = freeze_frames(y, d.frozen)
    rot, trans, _ = object_pose(y, d.object_rotation_ref)
    per = smoothness_by_frame(y.hand_translation, trans, rot, d.valid, w.rotation_smoothness)
    other = _other_hand(y, args)
    per = per + _hand_poses_smoothness(y, d, w, other, hand_pose_smoothness_by_frame)
    if other is not None:
        present = d.valid & d.other_hand.present
        per = per + translation_smoothness_by_frame(other[0].translation, present)
    return w.smoothness * per


def stage3_objective(y: WindowVariables, args: ObjectiveArgs) -> Float[Array, ""]:
    """The scalar objective (optimistix signature ``fn(y, args)``)."""
    return stage3_objective_with_terms(y, args)[0]
