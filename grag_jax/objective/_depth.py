"""Depth term: rendered depth against the pointmap's, and the contact coupling.

The paper's form (``depth_mode = "paper"``) compares medians and couples the two shapes' depths:

    L_depth = sum_t (z^h_t - z^pm,h_t)^2 + (z^o_t - z^pm,o_t)^2 + c_t (z^o_t - z^h_t)^2

It is biased at the truth, for two reasons. The coupling pulls the median depths of hand and
object together, but in a grasp the visible hand is truly 4-6 cm nearer the camera than the
visible object, so even exact inputs are pushed apart from the truth. And the median of the
visible points' depth weighs the points as they are spread over the surface, the pointmap's
median weighs pixels: the hand's vertices, dense on the fingers and including front-facing
points hidden behind other fingers, read 6-18 mm deeper than the depth map over the hand mask.

The unbiased form (``depth_mode = "unbiased"``, the default; :func:`depth_residual_frame_loss`)
measures the rendered depth where the pointmap is measured: at the pixel each visible point
projects to. r^x_t = median over the visible points of x inside mask x of (z_j - D_t(u_j)), the
depth map D read at the point's pixel; a point hidden behind another part of the same shape
reads a nearer D and a positive residual, which the median ignores while such points are a
minority. The coupling compares the two shapes' depth errors, i.e. the rendered hand-object
depth difference with the pointmap's:

    L_depth = sum_t (r^h_t)^2 + (r^o_t)^2 + c_t (r^o_t - r^h_t)^2

Both forms are 0 at the truth with exact depth only in the unbiased one.

Both read the depth map as ``depth_scale * D`` (``WindowVariables.depth_scale``; 1 and
fixed in the paper): monocular metric depth is right up to a global factor, which the hand's
image size can judge but a metric reading would pass on to every depth.

Rendered depth without a rasteriser: the median of the camera z of the visible surface points
of each shape that project into its own mask, which is what the median of a rendered depth
map over the mask measures. Visible surface points are the object Gaussians (hand vertices)
that face the camera (outward normal against the viewing ray: back faces are hidden by the
front ones), lie in front of the camera, and, for the object, are not covered by the hand
mask. When none of them falls into the mask (the pose has drifted off it), all visible
points are used, so the term still pulls the depth. The median is that of ``jnp.median``
(mean of the two middle values for an even count); its gradient flows to the middle
element(s), found by a bisection on the values' bit patterns rather than a sort. A pointmap
median is only used where the mask had valid depth pixels.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

__all__ = [
    "depth_frame_loss",
    "depth_slope_energy",
    "depth_residual_frame_loss",
    "masked_median",
    "median_indices",
    "order_statistics",
    "rendered_median_depth",
    "surface_residual_median",
]


def _order_key(values: Array) -> Array:
    """Unsigned integer keys with the order of the floats (IEEE bits, sign folded)."""
    bits = {4: jnp.uint32, 8: jnp.uint64}[values.dtype.itemsize]
    u = jax.lax.bitcast_convert_type(values, bits)
    sign = bits(1) << (8 * values.dtype.itemsize - 1)
    return jnp.where((u & sign) != 0, ~u, u | sign)


def order_statistics(
    values: Float[ArrayLike, " N"],
    ranks: Int[ArrayLike, " R"],
    mask: Bool[ArrayLike, " N"] | None = None,
) -> Int[Array, " R"]:
    """Indices of the elements of rank ``ranks`` (0 = smallest) among ``values[mask]``.

    A radix search over order-preserving integer keys of the floats: the r-th smallest key is
    the least K with ``#{keys <= K} > r``, found four bits at a time (15 comparison-and-count
    thresholds per pass, all ranks at once), so it costs a few vectorised passes over the
    array where a sort costs a comparator call per pair (about ten times slower for 2000
    values on CPU). Ties return the first index, as
    a stable sort does. Unselected entries rank after every selected one; ``ranks`` must lie
    in ``[0, len(values))``. No gradient: the result is a discrete choice.
    """
    values = jax.lax.stop_gradient(jnp.asarray(values))
    mask = jnp.ones(values.shape, bool) if mask is None else jnp.asarray(mask, bool)
    return _select_ranks(values, jnp.asarray(ranks), mask)


#: Bits of the key resolved per pass: 15 thresholds at once, 8 passes for 32-bit floats.
_DIGIT_BITS = 4


@jax.jit  # one small program, also when called eagerly
def _select_ranks(values: Array, ranks: Array, mask: Array) -> Array:
    keys = _order_key(values)
    dtype = keys.dtype
    largest = np.array(np.iinfo(dtype).max, dtype)
    keys = jnp.where(mask, keys, largest)
    radix = 1 << _DIGIT_BITS
    passes = 8 * dtype.itemsize // _DIGIT_BITS
    digits = jnp.arange(1, radix, dtype=dtype)

    def one_pass(k, lo):
        # The answer lies in [lo, lo + radix * width); find its digit at this shift: the
        # number of thresholds lo + d * width - 1 (d = 1 .. radix - 1) with at most `rank`
        # keys at or below them.
        shift = (passes - 1 - k) * _DIGIT_BITS
        width = jnp.left_shift(np.array(1, dtype), shift.astype(dtype))
        thresholds = lo[:, None] + (digits * width - np.array(1, dtype))[None, :]  # [R, radix-1]
        below = jnp.sum(keys[None, None, :] <= thresholds[..., None], axis=-1)
        digit = jnp.sum(below <= ranks[:, None], axis=-1).astype(dtype)
        return lo + digit * width

    # A loop, not unrolled passes: the keys enter it as one materialised array. Unrolled,
    # XLA's CPU backend fused the keys' producers (the depths, the masks and their pixel
    # lookups) into every pass's comparisons and recomputed them for each of the 30
    # thresholds: about five times slower inside the objective.
    # The start derives from the keys and ranks so that, under `shard_map`, it varies over
    # the mapped axes like the loop's result (a loop carry must keep its type).
    start = (ranks * 0).astype(dtype) + (keys[0] & np.array(0, dtype))
    lo = jax.lax.fori_loop(0, passes, one_pass, start)
    return jnp.argmax(keys[None, :] == lo[:, None], axis=1)


def median_indices(values: Float[ArrayLike, " N"], mask: Bool[ArrayLike, " N"]) -> Int[Array, " 2"]:
    """Indices of the two middle elements of ``values[mask]`` (the same one twice for an odd
    count; any valid index for an empty selection). No gradient: a discrete choice."""
    values = jnp.asarray(values)
    mask = jnp.asarray(mask, bool)
    n = values.shape[0]
    count = jnp.sum(mask)
    ranks = jnp.stack([jnp.clip((count - 1) // 2, 0, n - 1), jnp.clip(count // 2, 0, n - 1)])
    return order_statistics(values, ranks, mask)


def masked_median(
    values: Float[ArrayLike, " N"],
    mask: Bool[ArrayLike, " N"],
    indices: Int[ArrayLike, " 2"] | None = None,
):
    """``(median of values[mask], count > 0)``; the median is 0 for an empty selection.

    The two middle elements are found without gradient (:func:`median_indices`, or the
    ``indices`` a caller found once for several medians over the same values: they depend on
    the values only, not on their derivatives) and then read from ``values``, so the
    gradient flows to them exactly as through a sort.
    """
    values = jnp.asarray(values)
    mask = jnp.asarray(mask, bool)
    if indices is None:
        indices = median_indices(values, mask)
    middle = values[jnp.asarray(indices)]
    has = jnp.any(mask)
    return jnp.where(has, 0.5 * (middle[0] + middle[1]), 0.0), has


def rendered_median_depth(
    z: Float[ArrayLike, " N"],
    visible: Bool[ArrayLike, " N"],
    in_mask: Bool[ArrayLike, " N"],
):
    """Median depth of visible points in the mask, else of all visible points."""
    visible = jnp.asarray(visible, bool)
    sel = visible & jnp.asarray(in_mask, bool)
    sel = jnp.where(jnp.any(sel), sel, visible)
    return masked_median(z, sel)


def _coupling(object_error, hand_error, present, contact, moves_object: bool):
    """The contact coupling ``c_t (e_o - e_h)^2`` of one frame (0 where ``present`` is
    False); ``moves_object`` (static) False holds the object's side: the value is unchanged,
    the derivative reaches the hand only."""
    if not moves_object:
        object_error = jax.lax.stop_gradient(object_error)
    return jnp.where(present, contact * (object_error - hand_error) ** 2, 0.0)


def depth_frame_loss(
    z_object,
    has_object,
    z_hand,
    has_hand,
    pm_median: Float[ArrayLike, " 2"],
    pm_valid: Bool[ArrayLike, " 2"],
    contact,
    depth_scale=1.0,
    with_object: bool = True,
    object_depth_scale=None,
    coupling_moves_object: bool = True,
) -> Float[Array, ""]:
    """One frame's L_depth given rendered medians (object, hand) and pointmap medians (read
    as ``depth_scale`` times their values). ``with_object`` (static) False leaves out the
    object's own term: the hand's term and its coupling, for a window's second hand.
    ``object_depth_scale``: the factor the object's median is read with (None: ``depth_scale``;
    the objective passes it without derivative to let the hand alone set the scale).
    ``coupling_moves_object`` (static) False holds the object in the coupling: its value is
    unchanged, its derivative reaches the hand only."""
    if object_depth_scale is None:
        object_depth_scale = depth_scale
    pm_median = jax.lax.stop_gradient(jnp.asarray(pm_median)) * jnp.stack(
        [jnp.asarray(object_depth_scale), jnp.asarray(depth_scale)]
    )
    pm_valid = jnp.asarray(pm_valid, bool)
    obj = jnp.where(has_object & pm_valid[0], (z_object - pm_median[0]) ** 2, 0.0)
    hand = jnp.where(has_hand & pm_valid[1], (z_hand - pm_median[1]) ** 2, 0.0)
    couple = _coupling(z_object, z_hand, has_object & has_hand, contact, coupling_moves_object)
    if not with_object:
        return hand + couple
    return obj + hand + couple


def surface_residual_median(
    residuals: Float[ArrayLike, " N"], mask: Bool[ArrayLike, " N"], window: float
):
    """``(median residual of the points on the visible surface, any selected)``.

    Front-facing points hidden behind another part of the same shape (the palm and inner
    finger surfaces behind curled fingers) read the occluder's nearer depth: their residual
    ``z - D(u)`` is too large by the occluder's thickness, and in a grasp they are the
    majority (56 % of the hand's front-facing vertices in its mask, at the true pose, on a
    heavy-occlusion sequence), which moves the plain median by 2 cm. The visible points'
    residuals form the lowest cluster: starting from the lower quartile, twice take the
    median of the residuals within ``window`` (metres) of the current estimate. With
    ``window <= 0`` it is the plain median. The selections carry no gradient; it flows to
    the middle element(s) as in `masked_median`.
    """
    residuals = jnp.asarray(residuals)
    mask = jnp.asarray(mask, bool)
    if window <= 0:
        return masked_median(residuals, mask)
    fixed = jax.lax.stop_gradient(residuals)
    n = residuals.shape[0]
    count = jnp.sum(mask)
    quartile = jnp.clip((count - 1) // 4, 0, n - 1)
    centre = fixed[order_statistics(fixed, quartile[None], mask)[0]]
    for _ in range(2):
        near = mask & (jnp.abs(fixed - centre) <= window)
        value, _ = masked_median(residuals, near)
        centre = jax.lax.stop_gradient(value)
    has = count > 0
    return jnp.where(has, value, 0.0), has


def depth_residual_frame_loss(
    z_object,
    d_object,
    visible_object,
    z_hand,
    d_hand,
    visible_hand,
    contact,
    window: float = 0.0,
    depth_scale=1.0,
    with_object: bool = True,
    object_median: Int[ArrayLike, " 2"] | None = None,
    object_depth_scale=None,
    coupling_moves_object: bool = True,
) -> Float[Array, ""]:
    """One frame's unbiased L_depth (see the module docstring).

    ``z_*`` are the camera depths of the points, ``d_*`` the observed depth at their pixels
    (0 = invalid; no derivative flows into them, nor through their pixel lookup),
    ``visible_*`` which points are visible and inside their own mask; ``window`` as in
    `surface_residual_median`, for the hand (0: plain medians); the depth map is read as
    ``depth_scale * d``. ``with_object`` (static) False leaves out the object's own term (as
    in `depth_frame_loss`). ``object_median``: the `median_indices` of the object's
    residuals, when the caller has them (`depth_slope_energy` reads the same median).
    ``object_depth_scale``: the factor the object's observed depths are read with (None:
    ``depth_scale``), as in `depth_frame_loss`. ``coupling_moves_object`` (static) False
    holds the object's residual in the coupling, as in `depth_frame_loss`.
    """
    if object_depth_scale is None:
        object_depth_scale = depth_scale
    d_object = jax.lax.stop_gradient(jnp.asarray(d_object))
    d_hand = jax.lax.stop_gradient(jnp.asarray(d_hand))
    sel_o = jnp.asarray(visible_object, bool) & (d_object > 0)
    sel_h = jnp.asarray(visible_hand, bool) & (d_hand > 0)
    # The object's front-facing Gaussians are rarely hidden by the object itself (a median
    # residual of 0.0 mm at the truth of a curved banana), and away from the truth its
    # residuals spread with the pose error, so a window would select by that error: the
    # object keeps the plain median.
    r_o, has_o = masked_median(
        jnp.asarray(z_object) - object_depth_scale * d_object, sel_o, object_median
    )
    r_h, has_h = surface_residual_median(jnp.asarray(z_hand) - depth_scale * d_hand, sel_h, window)
    obj = jnp.where(has_o, r_o * r_o, 0.0)
    hand = jnp.where(has_h, r_h * r_h, 0.0)
    couple = _coupling(r_o, r_h, has_o & has_h, contact, coupling_moves_object)
    if not with_object:
        return hand + couple
    return obj + hand + couple


def depth_slope_energy(
    z: Float[ArrayLike, " N"],
    d: Float[ArrayLike, " N"],
    visible: Bool[ArrayLike, " N"],
    lateral: Float[ArrayLike, "N 2"],
    depth_scale=1.0,
    clip=0.05,
    min_points: int = 8,
    median: Int[ArrayLike, " 2"] | None = None,
) -> Float[Array, ""]:
    """The part of a shape's depth residual that a plane across its visible points explains
    (metres^2): how far the shape is turned out of the image plane against the depth map.

    With ``r_j = z_j - depth_scale * d_j`` at the visible points with valid depth (``d > 0``),
    ``e_j = clip(r_j - median r, -clip, clip)`` and the points' camera-frame lateral
    coordinates ``x_j`` (metres) centred on their mean, the least-squares plane
    ``e ~ a + b . x`` has ``b = S^-1 g`` (``S`` the covariance of ``x``, ``g`` the covariance
    of ``x`` with ``e``) and the returned energy is the mean of ``(b . x_j)^2 = g^T S^-1 g``.

    Why: the medians of the depth term place a shape along the ray but say nothing of its
    tilt towards or away from the camera, which the silhouette sees only as a foreshortening
    (of either sign) and the colour only weakly; the depth map sees it directly as a slope.
    Two numbers per frame, not a dense pointmap loss: a depth offset of the whole shape (a
    monocular depth error of one segment) leaves the energy at 0, and the clip keeps pixels
    that read another surface (a hole's neighbour, the background at an edge) from
    dominating the fit. 0 with fewer than ``min_points`` (static) points; ``S`` is
    regularised by (1 mm)^2 so collinear points stay finite. ``median``: the
    `median_indices` of the residuals over the selected points, when the caller has them.
    """
    z = jnp.asarray(z)
    d = jax.lax.stop_gradient(jnp.asarray(d, z.dtype))
    x = jnp.asarray(lateral, z.dtype)
    sel = jnp.asarray(visible, bool) & (d > 0)
    r = z - depth_scale * d
    centre, _ = masked_median(r, sel, median)
    clip = jnp.asarray(clip, z.dtype)
    e = jnp.clip(r - centre, -clip, clip)
    w = sel.astype(z.dtype)
    count = jnp.sum(w)
    n = jnp.maximum(count, 1.0)
    xc = x - jnp.sum(w[:, None] * x, axis=0) / n
    wx = w[:, None] * xc
    cov = wx.T @ xc / n + jnp.asarray(1e-6, z.dtype) * jnp.eye(2, dtype=z.dtype)
    g = wx.T @ (e - jnp.sum(w * e) / n) / n
    det = cov[0, 0] * cov[1, 1] - cov[0, 1] * cov[1, 0]
    energy = (cov[1, 1] * g[0] ** 2 - 2.0 * cov[0, 1] * g[0] * g[1] + cov[0, 0] * g[1] ** 2) / det
    return jnp.where(count >= min_points, energy, 0.0)
