"""Static switches and dynamic weights of the Stage 3 objective.

Two kinds of settings, kept apart on purpose:

* :class:`ObjectiveConfig` is a frozen (hashable) dataclass of *static* choices: which terms
  exist, which variant of a term is used. Changing one changes the traced program, so it
  recompiles. This is how the paper's ablations are run (drop a term, swap the projection).
* :class:`LossWeights` is an ``eqx.Module`` whose leaves are *dynamic* scalars: the lambdas of
  the paper plus the colour bandwidth and lambda_R. Changing a value never recompiles.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._frames import FRAME_LOOPS

__all__ = [
    "DEPTH_MODES",
    "HAND_OUTLINES",
    "IMAGE_UNITS",
    "KNN_MODES",
    "SOG_NORMALISATIONS",
    "LossWeights",
    "ObjectiveConfig",
]

#: ``"table"``: per-frame neighbour table on a pixel grid, looked up at every evaluation;
#: ``"exact"``: true k nearest neighbours by ``lax.top_k`` at every evaluation (slow; reference).
KNN_MODES = ("table", "exact")
#: ``"none"``: E_t in pixel^2 as the paper writes it; ``"self"``: E_t / sum_i E_ii, in [0, 1].
#: ``"count"``: E_t / mean_i E_ii, the number of image Gaussians matched in full.
SOG_NORMALISATIONS = ("none", "self", "count")
#: ``"pixels"``: silhouette distances in px and joint residuals in px^2, as the paper writes
#: them; ``"normalised"``: both in units of the image width (px / W and px^2 / W^2).
IMAGE_UNITS = ("pixels", "normalised")
#: ``"unbiased"``: rendered depth read where the pointmap is (at the points' pixels), coupling
#: of the two shapes' depth errors; ``"paper"``: medians and c_t (z_o - z_h)^2 as written
#: (biased at the truth; see ``_depth``).
DEPTH_MODES = ("unbiased", "paper")
#: Which of the hand's contour-generator vertices on the footprint grid's outline the
#: silhouette term keeps (`hand_outline`): ``"grid"`` all of them; ``"fan"`` those whose own
#: projected fan leaves a gap (a folded fan covers its vertex); ``"exposed"`` of those, the
#: ones on the outline of the whole projected hand (no other triangle covers the point just
#: past the vertex: a finger over the palm or behind a nearer finger is covered).
HAND_OUTLINES = ("grid", "fan", "exposed")


@dataclasses.dataclass(frozen=True)
class ObjectiveConfig:
    """Static structure of the objective (hashable; part of the compiled program).

    Attributes:
        use_sog, use_silhouette, use_depth, use_joints2d, use_contact, use_smoothness: term
            switches; a switched-off term is not traced at all and reports 0 in the breakdown.
        use_visibility_gate: the hand-mask gate v_j of the SoG term (the paper's "w/o
            visibility gate" ablation switches it off). The same switch gates the silhouette
            boundaries by the other mask.
        anisotropic: EWA footprint (sigma^2 A A^T) with the general 2x2 overlap instead of the
            isotropic f_bar s rho / z footprint (paper, supplementary 10.5).
        knn_mode: see :data:`KNN_MODES`.
        num_neighbours: image Gaussians per object Gaussian in ``"exact"`` mode (the table
            carries its own count, fixed when the data is preprocessed).
        sog_normalisation: see :data:`SOG_NORMALISATIONS`. ``"count"`` (default) keeps E_t
            unsaturated-sensitive: a misaligned pose loses whole image Gaussians, and E_t
            counts them, so the SoG gradient is of the silhouette's order (docs/OBJECTIVE.md).
        sog_facing: only object Gaussians whose outward normal faces the camera enter E_t.
            The far side of the object projects onto the same pixels as the near side, with
            other colours; without a depth test its Gaussians saturate the image Gaussians
            with the wrong texture and blur the rotation signal.
        image_units: see :data:`IMAGE_UNITS`: the unit of the silhouette distance and the 2D
            joint residual, pixels as written, or normalised image coordinates (divided by
            the image width), in which the paper's weights balance the terms (docs/OBJECTIVE.md).
        contour_grid: cells per side of the occupancy grid (over the footprint's bounding box)
            that finds the object contour. Finer cells keep the contour on the outermost
            Gaussians: at 24 cells the contour Gaussians of a true pose sit 1.8 px inside the
            mask on average and the silhouette term inflates the object, at 48 cells 0.8 px.
            With the outline offset, 64 cells put the outline estimate's median within
            0.45 px of the mask boundary at the truth on the exact-inputs suite (48: up to
            0.64 px outside); finer grids leave holes in the footprint of 2000 Gaussians.
        contour_offset: add each contour Gaussian's depth inside the footprint's outline
            (`contour_depth`) to its SDT value, so the outline is what meets the mask
            boundary. Without it the L1 term puts the median contour Gaussian on the boundary
            and grows the object: +3.3 % scale with exact inputs at 48 cells, 0.0 % with it.
        contour_min_cell: the smallest contour cell, in radii of the object Gaussians seen at
            their mean depth (`outline_cell_floor`; 0: ``contour_grid - 3`` cells over the
            footprint whatever their size). Cells finer than the Gaussians' image spacing
            leave holes inside a compact object's footprint, whose Gaussians then count as
            contour far inside the mask (docs/OBJECTIVE.md, "Silhouette").
        hand_contour_grid: the same for the hand's vertices (fewer points: coarser).
        hand_outline: which of the hand's contour vertices on the footprint's outline the
            silhouette compares with the mask, one of :data:`HAND_OUTLINES`. A footprint
            cell is wider than a finger's fold: with ``"grid"`` the kept vertices' median
            sat 0.12 px inside the mask at the truth (``"exposed"``, the default: 0.05 px),
            and the L1 term pulled the hand nearer the camera (docs/OBJECTIVE.md,
            "Silhouette").
        contact_fraction: L_near averages the closest ``contact_fraction`` of the contact-zone
            vertices (1: the paper's mean over the whole zone, which pulls fingers that do not
            touch onto the surface too; 0, the default: the closest vertex alone, which is
            what a contact flag states: that the hand's nearest point touches the object).
        frame_loop: how the frames of a window are evaluated, one of ``FRAME_LOOPS``
            (``"map"``, ``"vmap"``; ``"auto"``: one after another on a CPU,
            where it keeps each frame's working set in cache, batched elsewhere). Changes
            speed only.
        frame_devices: host devices a window's frames are spread over (`_frames.split_frames`;
            the window length must divide evenly). 0 or 1: one device. Changes speed only.
            The tracker resolves ``terms.frame_devices = 0`` ("auto") to every host device
            when it solves one window at a time (sequential mode on a CPU split into devices)
            and to 1 where the devices already hold a window each (`tracker.frame_split`).
        depth_mode: see :data:`DEPTH_MODES`.
        depth_window: in the unbiased depth form, the residual of a shape is the median of
            its visible surface's residuals: those within this many metres of the lowest
            cluster (`surface_residual_median`), which leaves out front-facing points hidden
            behind another part of the same shape (0: the plain median; docs/OBJECTIVE.md).
        self_occlusion: the depth medians leave out points that a nearer part of their own
            shape covers (`grag_jax.geometry.occluded_by`: a sample of the same shape nearer
            by more than ``occlusion_margin`` metres in the 3x3 cells around it, cells of
            half the sample spacing seen from the camera: the hand's surface sampled at a
            third of its mean edge, the object Gaussians at their mean radius). In a grasp
            most of the hand's front-facing vertices inside its mask lie behind other
            fingers, and a mug's far inner wall behind its near wall; the depth map shows the
            nearer part there. A test by geometry: it does not look at the depth values
            (unlike ``depth_window``).
        occlusion_margin: see ``self_occlusion`` (metres).
        depth_coupling: whether the depth term couples the hand's and the object's depth in
            contact frames (the paper's third depth part; both depth forms). ``False`` leaves
            the contact flags to the contact term alone: with ``use_contact=False`` too, the
            objective sees no contact cue at all (the "w/o contact cues" ablation).
        coupling_moves_object: whether the coupling's gradient reaches the object (the
            paper's form pulls both). The coupling compares the hand's and the object's depth
            errors; both have their own depth terms, so it only matters where something else
            holds one of them off the map, and on the suite that was the hand (its
            articulation, the capsule's thickness): a joint pull passed the hand's error to
            the object. ``False`` (default) holds the object in the coupling, as the contact
            term does (``contact_moves_object``): the hand follows the object's depth error.
        depth_rotation: whether the depth term's gradient reaches the object rotation. Its
            residual is a median over points: the gradient flows through one point, whose
            lever arm about the centre turns the object by the depth error, a signal about
            translation, not orientation (docs/OBJECTIVE.md). ``False`` (the default) holds
            the rotation in the depth term only; translation and scale keep its full
            gradient. ``True`` is the paper's.
        depth_scale_from_object: whether the object's depth residuals reach the depth map's
            scale (``WindowVariables.depth_scale``). The object's size is a variable (the
            asset's is known only roughly), so its residuals carry no metric information: at
            any map scale the object fits as well, larger and further. What they do carry is
            the object's initialisation error (an object started too far pulls the scale up),
            which the scale then passes to the hand. ``False`` reads the map for the object
            at the scale the hand's residuals set (the hand's size is held: the one metric
            anchor); ``True`` (the default) lets both pull it: measured on the suite, the
            hand alone gave better CD_h but worse object rotation in both modes.
        depth_slope: whether the depth term also compares the object's tilt with the depth
            map's (`_depth.depth_slope_energy`: the part of the object's depth residual that a
            plane across its visible points explains, weighted by ``LossWeights.depth_slope``
            inside the depth term). The medians place the object along the ray only; a turn
            towards or away from the camera shows in the silhouette as a foreshortening of
            either sign and in the depth map as a slope (docs/OBJECTIVE.md, "Depth"). Ours;
            ``False`` is the paper's depth term.
        depth_articulation: whether the depth term's gradient reaches the hand's
            articulation, orientation and scale. The hand's residual is a median over
            vertices: its gradient flows through one vertex, whose finger it bends by the
            depth error. ``False`` leaves the hand's translation as the only variable the
            term moves (unbiased form; the paper form keeps its full gradient).
        contact_moves_object: whether the contact term's gradient reaches the object pose
            and scale. The paper pulls both; the object is observed over its whole visible
            surface (SoG, silhouette, depth) while the touching fingers are the least observed
            part of the hand, so a joint pull moves the object by the hand's articulation
            error. ``False`` (default) holds the object in this term: contact and penetration
            move the hand (docs/OBJECTIVE.md, the ablation).
        exact_contact_distance: L_near as the exact nearest-centre distance over all object
            Gaussians (the paper's min over the object surface) instead of phi_O^2 read from
            the object SDF grid (the default: the same distance up to trilinear interpolation,
            about 15 ms cheaper per 8-frame window on CPU).
    """

    use_sog: bool = True
    use_silhouette: bool = True
    use_depth: bool = True
    use_joints2d: bool = True
    use_contact: bool = True
    use_smoothness: bool = True
    use_visibility_gate: bool = True
    anisotropic: bool = False
    knn_mode: str = "table"
    num_neighbours: int = 64
    sog_normalisation: str = "count"
    sog_facing: bool = True
    image_units: str = "normalised"
    contour_grid: int = 64
    contour_offset: bool = True
    contour_min_cell: float = 1.0
    depth_window: float = 0.0
    self_occlusion: bool = True
    occlusion_margin: float = 0.01
    hand_contour_grid: int = 24
    hand_outline: str = "exposed"
    contact_fraction: float = 0.0
    exact_contact_distance: bool = False
    frame_loop: str = "auto"
    frame_devices: int = 1
    depth_mode: str = "unbiased"
    depth_coupling: bool = True
    coupling_moves_object: bool = False
    depth_rotation: bool = False
    depth_scale_from_object: bool = True
    depth_slope: bool = True
    depth_articulation: bool = True
    contact_moves_object: bool = False

    def __post_init__(self):
        if self.knn_mode not in KNN_MODES:
            raise ValueError(
                f"ObjectiveConfig.knn_mode must be one of {KNN_MODES}, got {self.knn_mode!r}"
            )
        if self.image_units not in IMAGE_UNITS:
            raise ValueError(
                f"ObjectiveConfig.image_units must be one of {IMAGE_UNITS}, "
                f"got {self.image_units!r}"
            )
        if self.sog_normalisation not in SOG_NORMALISATIONS:
            raise ValueError(
                f"ObjectiveConfig.sog_normalisation must be one of "
                f"{SOG_NORMALISATIONS}, got {self.sog_normalisation!r}"
            )
        if self.hand_outline not in HAND_OUTLINES:
            raise ValueError(
                f"ObjectiveConfig.hand_outline must be one of {HAND_OUTLINES}, "
                f"got {self.hand_outline!r}"
            )
        if self.depth_mode not in DEPTH_MODES:
            raise ValueError(
                f"ObjectiveConfig.depth_mode must be one of {DEPTH_MODES}, got {self.depth_mode!r}"
            )
        if self.frame_loop not in FRAME_LOOPS:
            raise ValueError(
                f"ObjectiveConfig.frame_loop must be one of {FRAME_LOOPS}, got {self.frame_loop!r}"
            )
        if self.frame_devices < 0:
            raise ValueError(
                f"ObjectiveConfig.frame_devices must be >= 0, got {self.frame_devices}"
            )
        if not self.depth_window >= 0:
            raise ValueError(
                f"ObjectiveConfig.depth_window must be >= 0 metres, got {self.depth_window}"
            )
        if not self.occlusion_margin >= 0:
            raise ValueError(
                f"ObjectiveConfig.occlusion_margin must be >= 0 metres, got {self.occlusion_margin}"
            )
        if self.num_neighbours < 1:
            raise ValueError(
                f"ObjectiveConfig.num_neighbours must be >= 1, got {self.num_neighbours}"
            )
        if self.contour_grid < 4 or self.hand_contour_grid < 4:
            raise ValueError(
                f"ObjectiveConfig contour grids must be >= 4, got {self.contour_grid} and "
                f"{self.hand_contour_grid}"
            )
        if not self.contour_min_cell >= 0:
            raise ValueError(
                "ObjectiveConfig.contour_min_cell must be >= 0 Gaussian radii, got "
                f"{self.contour_min_cell}"
            )
        if not 0.0 <= self.contact_fraction <= 1.0:
            raise ValueError(
                f"ObjectiveConfig.contact_fraction must lie in [0, 1], got {self.contact_fraction}"
            )

    def replace(self, **changes) -> ObjectiveConfig:
        return dataclasses.replace(self, **changes)


def _scalar(value) -> Array:
    return jnp.asarray(value, dtype=jnp.result_type(float))


class LossWeights(eqx.Module):
    """Dynamic weights (every leaf a scalar array; new values never recompile).

    Defaults are the paper's: lambda_sog 0.05, sil 100, depth 1000, contact 1000, smooth 100,
    lambda_pen 5, sigma_c 0.15, except lambda_j2d: 50, not 0.5, because the joint residual is
    in normalised image units (px^2 / W^2), where 0.5 gave the term 0.1 % of the hand's
    gradient and left the articulation to terms that do not observe it (docs/OBJECTIVE.md,
    "2D joints"). ``rotation_smoothness`` (lambda_R) is ours: the
    paper names it without a value. We use 0.01 m^2/rad^2, which weighs an angular
    acceleration like the linear acceleration of a point 10 cm from the object centre (the
    size of a hand-held object), so rotation and translation jitter count alike.
    ``hand_articulation_smoothness`` (lambda_A, 0.001 m^2/rad^2: a joint angle's acceleration
    like the linear one of a point 3 cm out, a finger segment's length) and
    ``hand_orientation_smoothness`` (lambda_O, 0.01, the hand's size, as lambda_R) are ours:
    the paper smooths translations only, and a per-frame hand regressor's articulation
    jitters (docs/OBJECTIVE.md, "Smoothness").
    ``contact_margin`` is ours too: 1 cm (the paper's 0 pulls onto the surface). A contact
    flag says the hand is within a few millimetres of the object (ARCTIC's test is 3 mm);
    the asset's surface and its distance grid are a few millimetres off the true surface
    again, so inside 1 cm a pull is a bias, beyond it the hand is clearly apart
    (docs/OBJECTIVE.md, "Contact"). ``depth_slope`` (ours) weighs the object's depth slope
    energy against the depth term's medians (both metres^2, inside the depth term's weight)
    and ``depth_slope_clip`` (metres) bounds each point's residual about the median in it.
    """

    sog: Float[Array, ""] = eqx.field(default=0.05, converter=_scalar)
    silhouette: Float[Array, ""] = eqx.field(default=100.0, converter=_scalar)
    depth: Float[Array, ""] = eqx.field(default=1000.0, converter=_scalar)
    joints2d: Float[Array, ""] = eqx.field(default=50.0, converter=_scalar)
    contact: Float[Array, ""] = eqx.field(default=1000.0, converter=_scalar)
    smoothness: Float[Array, ""] = eqx.field(default=100.0, converter=_scalar)
    penetration: Float[Array, ""] = eqx.field(default=5.0, converter=_scalar)
    sigma_color: Float[Array, ""] = eqx.field(default=0.15, converter=_scalar)
    contact_margin: Float[Array, ""] = eqx.field(default=0.01, converter=_scalar)
    rotation_smoothness: Float[Array, ""] = eqx.field(default=0.01, converter=_scalar)
    hand_articulation_smoothness: Float[Array, ""] = eqx.field(default=0.001, converter=_scalar)
    hand_orientation_smoothness: Float[Array, ""] = eqx.field(default=0.01, converter=_scalar)
    depth_slope: Float[Array, ""] = eqx.field(default=1.0, converter=_scalar)
    depth_slope_clip: Float[Array, ""] = eqx.field(default=0.05, converter=_scalar)
