"""Silhouette term: |Phi^x| of the mask's signed distance transform on the rendered boundary.

    L_sil = sum_t sum_{x in {o, h}} mean_{u in B^x_t} |Phi^x_t(u)|

``Phi`` is precomputed per frame (OpenCV, pixels, negative inside) and read bilinearly at the
projected boundary points, so the gradient is the SDT's gradient at those points.

Boundaries without a rasteriser:

* hand: the MANO silhouette vertices (``grag_jax.hand.silhouette_weights``, the contour
  generator seen from the camera) that also lie on the outline of the projected vertex
  footprint (the grid test below), which drops inner contours such as a finger over the palm.
  A footprint cell is wider than a finger's fold, so some of its vertices still lie inside
  the silhouette: where a fan folds over (the vertex's projected triangles cover all
  directions around it) or where a nearer finger covers the vertex. With
  ``hand_outline = "fan"`` the folded ones are dropped too (`hand_outline`, `fan_outline`),
  with ``"exposed"`` (the default) the covered ones as well (`outline_exposed`: a point just
  past the vertex lies in another projected triangle): those vertices read negative
  distances at the truth and pulled the hand nearer the camera;
* object: the projected object Gaussians on the contour of the projected footprint. Their
  centres are binned into a ``G x G`` occupancy grid over the footprint's bounding box (square
  cells, one-cell margin); a 3x3 closing fills pinholes between samples, and the Gaussians in
  occupied cells that touch an empty cell of the closed footprint are the contour. The
  selection is a discrete choice (no gradient); it is recomputed at every evaluation.

Only visible boundary points count: in front of the camera, inside the image, and (with the
visibility gate) not covered by the *other* mask: a hand contour vertex projecting into the
object mask lies behind the object, an object contour Gaussian in the hand mask behind the hand.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ..geometry import projected_radius, vertex_fans
from ..hand import HandModel, silhouette_weights
from ._sampling import in_image, pixel_lookup, sample_bilinear

__all__ = [
    "boundary_mean_abs",
    "contour_and_depth",
    "contour_depth",
    "fan_outline",
    "hand_outline",
    "outline_exposed",
    "object_contour",
    "object_outline",
    "outline_cell_floor",
    "outline_offset",
]


def _neighbourhood(occ: Array, reduce) -> Array:
    # 3x3 neighbourhood with everything outside the grid empty (False).
    p = jnp.pad(occ, 1)
    h, w = occ.shape
    out = occ
    for dy in range(3):
        for dx in range(3):
            out = reduce(out, p[dy : dy + h, dx : dx + w])
    return out


def _dilate(occ: Array) -> Array:
    return _neighbourhood(occ, jnp.logical_or)


def _erode(occ: Array) -> Array:
    return _neighbourhood(occ, jnp.logical_and)


def _footprint_cells(uv: Array, ok: Array, grid: int, min_cell=0.0) -> tuple[Array, Array]:
    """Cell (column, row) of every point, and the closed occupancy of the ``ok`` points.

    The cells span the footprint's bounding box in ``grid - 3`` cells, or in fewer where that
    would make them smaller than ``min_cell`` pixels (`outline_cell_floor`).
    """
    any_ok = jnp.any(ok)
    big = jnp.asarray(1e30, uv.dtype)
    lo = jnp.min(jnp.where(ok[:, None], uv, big), axis=0)
    hi = jnp.max(jnp.where(ok[:, None], uv, -big), axis=0)
    lo = jnp.where(any_ok, lo, 0.0)
    hi = jnp.where(any_ok, hi, 1.0)
    span = jnp.max(hi - lo)
    # The extreme points land at cell coordinates grid / 2 +- spans / 2, which is mid-cell,
    # never on a cell edge (where rounding would flip them between cells), when the number of
    # cells the span covers has the parity of grid - 3; at least one empty margin cell.
    most = grid - 3
    fit = jnp.floor(span / jnp.maximum(jnp.asarray(min_cell, uv.dtype), 1e-6))
    fit = fit - jnp.mod(fit - most, 2)
    spans = jnp.clip(fit, 2 - most % 2, most)
    cell = jnp.maximum(span / spans, 1e-6)
    centre = 0.5 * (lo + hi)
    ij = jnp.floor((uv - centre) / cell + grid / 2).astype(jnp.int32)
    ij = jnp.clip(ij, 0, grid - 1)
    occ = jnp.zeros((grid, grid), bool).at[ij[:, 1], ij[:, 0]].max(ok)
    return ij, _erode(_dilate(occ))


def object_contour(
    uv: Float[ArrayLike, "N 2"], ok: Bool[ArrayLike, " N"], grid: int = 24, min_cell=0.0
) -> Bool[Array, " N"]:
    """Which points lie on the contour of the projected footprint of the ``ok`` points
    (cells no smaller than ``min_cell`` pixels)."""
    uv = jax.lax.stop_gradient(jnp.asarray(uv))
    ok = jnp.asarray(ok, bool)
    return _on_contour(ok, *_footprint_cells(uv, ok, grid, min_cell))


def _on_contour(ok: Array, ij: Array, closed: Array) -> Array:
    boundary = closed & ~_erode(closed)
    return ok & boundary[ij[:, 1], ij[:, 0]]


#: The outward normal of a contour cell is the mean direction to the empty cells within this
#: many cells of it. From the 3x3 neighbours alone (reach 1) it takes a few directions only;
#: tilted against a curved outline, it lets a neighbour along the outline lead the cell's
#: point, and the outline estimate overshot the mask at the truth (median 0.29 / 0.44 px on
#: the bottle's and the banana's exact sequences, 0.17 / 0.25 px with reach 2;
#: `benchmarks/contour_offsets.py`), which pulled the object's scale down.
_NORMAL_REACH = 2


def contour_and_depth(
    uv: Float[ArrayLike, "N 2"],
    ok: Bool[ArrayLike, " N"],
    grid: int = 24,
    *,
    min_cell=0.0,
    normal_reach: int = _NORMAL_REACH,
) -> tuple[Bool[Array, " N"], Float[Array, " N"]]:
    """`object_contour` and `contour_depth` from one occupancy grid (``normal_reach``: see
    `_NORMAL_REACH`)."""
    uv = jnp.asarray(uv)
    ok = jnp.asarray(ok, bool)
    cells = _footprint_cells(jax.lax.stop_gradient(uv), ok, grid, min_cell)
    depth = _depth_in_cells(uv, ok, grid, *cells, normal_reach)
    return _on_contour(ok, *cells), depth


def contour_depth(
    uv: Float[ArrayLike, "N 2"], ok: Bool[ArrayLike, " N"], grid: int = 24
) -> Float[Array, " N"]:
    """How far inside the footprint's outline each point lies (pixels, >= 0).

    A contour cell is about one cell deep, so the points `object_contour` selects lie up to a
    cell inside the outline, and the L1 silhouette term, whose minimum puts the *median*
    contour point on the mask boundary, would grow the object by about half a cell per side
    (3 % of its size at the default grid, measured with exact inputs). The outline near a
    point is the outermost ``ok`` point of its 3x3 cell neighbourhood along the cell's outward
    normal (the mean direction to the empty cells of the closed footprint within
    `_NORMAL_REACH` cells); the depth
    is that point's lead over this one, ``(uv_outer - uv_i) . n``. Which point is outermost and
    the normal are discrete choices (no gradient); the two positions carry their gradient, so
    ``Phi(uv_i) + depth_i`` is Phi at the outline point to first order, and its derivative
    moves the outline.
    """
    return contour_and_depth(uv, ok, grid)[1]


def _depth_in_cells(
    uv: Array, ok: Array, grid: int, ij: Array, closed: Array, normal_reach: int
) -> Array:
    fixed = jax.lax.stop_gradient(uv)
    n = uv.shape[0]
    r = normal_reach
    empty = jnp.pad(~closed, r, constant_values=True).astype(uv.dtype)
    offsets = [(dx, dy) for dy in (-1, 0, 1) for dx in (-1, 0, 1)]
    window = lambda dx, dy: empty[r + dy : r + dy + grid, r + dx : r + dx + grid]
    reach = [(dx, dy) for dy in range(-r, r + 1) for dx in range(-r, r + 1)]
    nx = sum(dx * window(dx, dy) for dx, dy in reach)
    ny = sum(dy * window(dx, dy) for dx, dy in reach)
    norm = jnp.sqrt(nx * nx + ny * ny)
    safe = jnp.where(norm > 0, norm, 1.0)
    normal = jnp.stack(
        [jnp.where(norm > 0, nx / safe, 0.0), jnp.where(norm > 0, ny / safe, 0.0)], -1
    )
    # lead[c] = max over the ok points j of c's 3x3 neighbourhood of uv_j . normal[c], and
    # outer[c] the index of that point (the highest index among ties).
    lowest = jnp.asarray(-1e30, uv.dtype)
    lead = jnp.full((grid, grid), lowest, uv.dtype)
    targets = []
    for dx, dy in offsets:
        col, row = ij[:, 0] + dx, ij[:, 1] + dy
        inside = ok & (col >= 0) & (col < grid) & (row >= 0) & (row < grid)
        col, row = jnp.clip(col, 0, grid - 1), jnp.clip(row, 0, grid - 1)
        reach = jnp.where(inside, jnp.sum(fixed * normal[row, col], axis=-1), lowest)
        lead = lead.at[row, col].max(reach)
        targets.append((row, col, reach))
    outer = jnp.full((grid, grid), -1, jnp.int32)
    index = jnp.arange(n, dtype=jnp.int32)
    for row, col, reach in targets:
        wins = (reach == lead[row, col]) & (reach > lowest)
        outer = outer.at[row, col].max(jnp.where(wins, index, -1))
    own_row, own_col = ij[:, 1], ij[:, 0]
    # Every ok point is in its own neighbourhood, so its cell has an outermost point.
    j = jnp.clip(outer[own_row, own_col], 0, n - 1)
    depth = jnp.sum((uv[j] - uv) * normal[own_row, own_col], axis=-1)
    return jnp.where(ok, depth, 0.0)


def object_outline(
    uv: Float[ArrayLike, "N 2"],
    in_front: Bool[ArrayLike, " N"],
    occluded: Bool[ArrayLike, "H W"],
    grid: int,
    *,
    offset: bool = True,
    visibility_gate: bool = True,
    min_cell=0.0,
    normal_reach: int = _NORMAL_REACH,
) -> tuple[Bool[Array, " N"], Float[Array, " N"] | float]:
    """The object points the silhouette term compares with the mask boundary, and their depth.

    The contour of the footprint of the projected Gaussians in front of the camera
    (`contour_and_depth`; without ``offset`` `object_contour` and depth 0), kept where the
    nearest pixel is in the image and, with the visibility gate, not ``occluded`` (a hand's
    mask, `WindowData.occluder_mask`: under a hand the object's outline is hidden). The one
    definition for the objective and for diagnostics that measure the outline against the
    mask. ``min_cell``: the smallest cell in pixels (`outline_cell_floor`; 0: ``grid - 3``
    cells over the footprint whatever their size).
    """
    uv = jnp.asarray(uv)
    if offset:
        contour, depth = contour_and_depth(
            uv, in_front, grid, min_cell=min_cell, normal_reach=normal_reach
        )
    else:
        contour, depth = object_contour(uv, in_front, grid, min_cell), 0.0
    occluded = jnp.asarray(occluded, bool)
    contour = contour & in_image(uv, *occluded.shape)
    if visibility_gate:
        contour = contour & ~pixel_lookup(occluded, uv)
    return contour, depth


def outline_cell_floor(
    intrinsics: Float[ArrayLike, "3 3"],
    z: Float[ArrayLike, " N"],
    in_front: Bool[ArrayLike, " N"],
    sample_radius,
    factor,
) -> Float[Array, ""]:
    """The smallest contour cell (pixels) for samples of ``sample_radius`` (metres): ``factor``
    times that radius seen at the mean depth of the points in front of the camera.

    A footprint cell smaller than the samples' image spacing is empty where no centre
    happens to fall, inside the footprint too, and the Gaussians around such a hole count as
    contour, pixels inside the mask: a compact object (a mug) has more Gaussians per image
    area than an elongated one, whose footprint the same grid covers with fewer cells. The
    radius of the object Gaussians is about their spacing (`grag_jax.sog`). No gradient:
    the cell size is a discrete choice of which points form the contour.
    """
    z = jax.lax.stop_gradient(jnp.asarray(z))
    in_front = jnp.asarray(in_front, bool)
    count = jnp.sum(in_front)
    mean_z = jnp.sum(jnp.where(in_front, z, 0.0)) / jnp.maximum(count, 1)
    radius_px = projected_radius(
        jnp.asarray(intrinsics), jnp.reshape(sample_radius, (1,)), mean_z[None], (count > 0)[None]
    )[0]
    return jax.lax.stop_gradient(factor * radius_px)


def outline_offset(
    sdt: Float[ArrayLike, "H W"],
    uv: Float[ArrayLike, "N 2"],
    depth: Float[ArrayLike, " N"] | float = 0.0,
) -> Float[Array, " N"]:
    """``Phi(uv_n) + depth_n``: the signed distance (pixels, negative inside) of the outline
    estimated at each point from the mask boundary; what the silhouette term drives to 0."""
    return sample_bilinear(sdt, uv) + depth


def boundary_mean_abs(
    sdt: Float[ArrayLike, "H W"],
    uv: Float[ArrayLike, "N 2"],
    weights: Float[ArrayLike, " N"],
    depth: Float[ArrayLike, " N"] | float = 0.0,
) -> Float[Array, ""]:
    """``sum_n w_n |Phi(uv_n) + depth_n| / sum_n w_n`` (0 when no point has weight).

    ``depth``: how far inside the outline each point lies (`contour_depth`), so that the
    outline, not the point, is compared with the mask boundary (Phi has unit gradient).
    """
    weights = jnp.asarray(weights)
    phi = outline_offset(sdt, uv, depth)
    # |x| has a kink at 0; sqrt(x^2 + eps^2) - eps is smooth and equal to |x| to 1e-3 px.
    abs_phi = jnp.sqrt(phi * phi + 1e-6) - 1e-3
    total = jnp.sum(weights)
    return jnp.where(total > 0, jnp.sum(weights * abs_phi) / jnp.maximum(total, 1e-12), 0.0)


#: How far (radians) `fan_outline` turns each fan edge to look just past it: far enough from
#: the edge for a float32 cross product to tell the sides apart, near enough that no other
#: edge of a real mesh's fan lies between.
_FAN_TURN = 1e-3


def _cross(a: Array, b: Array) -> Array:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def fan_outline(uv: Float[ArrayLike, "V 2"], fans: Int[ArrayLike, "V K 2"]) -> Bool[Array, " V"]:
    """Which vertices lie on the outline of their own projected fan (no gradient).

    ``fans``: `grag_jax.geometry.vertex_fans`. Vertex ``i``'s fan is the triangles
    ``(uv_i, uv_b, uv_c)``; each covers the cone between its two edges at ``uv_i`` (under
    pi: a triangle's angle). A vertex inside the projected surface has a fan covering every
    direction around it; one on the outline leaves a gap. A gap's sides are fan edges, so
    it suffices to look just past each edge: every edge direction turned by +-`_FAN_TURN`
    is tested against every triangle's cone, and the vertex is on the outline when one such
    direction lies in none. Degenerate (zero-area) triangles and the padding cover nothing;
    a vertex no face uses (padding alone), or without a finite pixel, is on no outline.
    """
    uv = jax.lax.stop_gradient(jnp.asarray(uv))
    fans = jnp.asarray(fans)
    a = uv[fans[..., 0]] - uv[:, None, :]  # [V, K, 2]
    b = uv[fans[..., 1]] - uv[:, None, :]
    area = _cross(a, b)
    real = fans[..., 0] != fans[..., 1]
    side = jnp.where(real, jnp.sign(area), 0.0)  # 0: covers nothing
    c, s = jnp.cos(_FAN_TURN), jnp.sin(_FAN_TURN)
    turn = lambda v, sign: jnp.stack(
        [c * v[..., 0] - sign * s * v[..., 1], sign * s * v[..., 0] + c * v[..., 1]], -1
    )
    probes = jnp.concatenate([turn(a, 1.0), turn(a, -1.0), turn(b, 1.0), turn(b, -1.0)], 1)
    long = lambda v: real & (jnp.sum(v * v, axis=-1) > 0)
    probe_ok = jnp.concatenate([long(a), long(a), long(b), long(b)], 1)  # [V, 4K]
    # probe p in the cone of triangle k: both turn the same way as the triangle, a -> p -> b.
    after_a = side[:, None, :] * _cross(a[:, None], probes[:, :, None]) > 0  # [V, 4K, K]
    before_b = side[:, None, :] * _cross(probes[:, :, None], b[:, None]) > 0
    covered = jnp.any(after_a & before_b, axis=-1)
    # A vertex without a finite pixel (behind the camera) is on no outline.
    return jnp.any(probe_ok & ~covered, axis=-1) & jnp.all(jnp.isfinite(uv), axis=-1)


#: How far (pixels) past a candidate outline vertex, away from its fan, `outline_exposed`
#: looks for another triangle of the mesh: past the rounding of float32 pixel coordinates,
#: well inside a pixel.
_PROBE_PX = 0.3


def outline_exposed(
    uv: Float[ArrayLike, "V 2"],
    fans: Int[ArrayLike, "V K 2"],
    faces: Int[ArrayLike, "F 3"],
    candidates: Bool[ArrayLike, " V"],
    budget: int,
) -> Bool[Array, " V"]:
    """Which ``candidates`` lie on the outline of the whole projected mesh (no gradient).

    The outline of a projected mesh is the boundary of the union of its projected
    triangles, whatever their depth, so no depth test (and no margin) is needed: a vertex
    lies on it when a point just past it, away from its own fan (`_PROBE_PX` pixels along
    minus the mean of its fan's unit edge directions; ``fans``: `vertex_fans`), lies in no
    projected triangle of ``faces``. A finger's contour over the palm or behind a nearer
    finger is covered there; a z-buffer of samples instead spreads the nearer finger past
    its own outline and drops the vertices beside it too. Static shapes: the first
    ``budget`` candidates (by index) are tested, ``budget x F`` point-in-triangle tests,
    and any beyond keep their candidacy.
    """
    uv = jax.lax.stop_gradient(jnp.asarray(uv))
    fans = jnp.asarray(fans)
    faces = jnp.asarray(faces)
    candidates = jnp.asarray(candidates, bool)
    n = uv.shape[0]
    budget = min(int(budget), n)
    order = jnp.argsort(~candidates, stable=True)[:budget]  # candidates first
    own = uv[order]
    a = uv[fans[order, :, 0]] - own[:, None]
    b = uv[fans[order, :, 1]] - own[:, None]
    real = (fans[order, :, 0] != fans[order, :, 1])[..., None]
    unit = lambda v: v / jnp.maximum(jnp.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
    inward = jnp.sum(jnp.where(real, unit(a) + unit(b), 0.0), axis=1)
    probe = own - _PROBE_PX * unit(inward)  # [B, 2]
    tri = uv[faces]  # [F, 3, 2]
    area = _cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    side = jnp.sign(area)
    inside = jnp.ones((budget, faces.shape[0]), bool)
    for k in range(3):
        p, q = tri[:, k], tri[:, (k + 1) % 3]
        inside &= side * _cross(q - p, probe[:, None] - p) > 0
    covered = jnp.any(inside & (area != 0), axis=-1)
    tested = jnp.zeros(n, bool).at[order].set(True)
    hidden = jnp.zeros(n, bool).at[order].set(covered)
    return candidates & ~(tested & hidden)


#: Outline candidates per frame `hand_outline` tests against the whole mesh: the hand's
#: contour-generator vertices on the footprint's outline whose fan leaves a gap numbered at
#: most 91 a frame on the fixed-point box (778 vertices); spares, not a cap in practice.
HAND_OUTLINE_BUDGET = 192


@functools.lru_cache(maxsize=8)
def _hand_fans(faces_frozen, num_vertices: int):
    """`vertex_fans` of a hand model's static faces, built once per model."""
    return vertex_fans(faces_frozen.array, num_vertices)


def hand_outline(
    vertices: Float[ArrayLike, "V 3"],
    uv: Float[ArrayLike, "V 2"],
    in_front: Bool[ArrayLike, " V"],
    hand: HandModel,
    rotation_wc: Float[ArrayLike, "3 3"],
    translation_wc: Float[ArrayLike, " 3"],
    grid: int,
    *,
    mode: str = "exposed",
) -> Bool[Array, " V"]:
    """The hand vertices the silhouette term compares with the mask boundary (no gradient).

    The contour generator seen from the camera (`silhouette_weights`) in front of it and on
    the outline of the projected vertex footprint (`object_contour` with ``grid`` cells):
    ``mode = "grid"``. With ``"fan"`` also on the outline of their own projected fan
    (`fan_outline`: a folded fan covers its vertex); with ``"exposed"`` also on the outline
    of the whole projected hand (`outline_exposed`: no other part of the hand covers the
    point just past the vertex). ``uv`` is the projection of ``vertices`` (passed in: the
    objective has it). Image bounds and the other masks are the caller's.
    """
    if mode not in ("grid", "fan", "exposed"):
        raise ValueError(f"hand_outline: mode must be grid, fan or exposed, got {mode!r}")
    vertices = jnp.asarray(vertices)
    in_front = jnp.asarray(in_front, bool)
    on_generator = silhouette_weights(vertices, hand, rotation_wc, translation_wc) > 0
    keep = on_generator & in_front & object_contour(uv, in_front, grid)
    if mode != "grid":
        fans = _hand_fans(hand.faces_frozen, vertices.shape[0])
        keep = keep & fan_outline(uv, fans)
        if mode == "exposed":
            keep = outline_exposed(uv, fans, hand.faces, keep, HAND_OUTLINE_BUDGET)
    return keep
