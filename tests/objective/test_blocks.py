"""Building blocks: sampling, neighbour table, signed distance transform, median, contour."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads
from objective_synth import fd_check

from grag_jax.objective import (
    build_neighbour_table,
    pointmap_median_depths,
    signed_distance_transform,
)
from grag_jax.objective._depth import (
    masked_median,
    order_statistics,
    rendered_median_depth,
    surface_residual_median,
)
from grag_jax.objective._neighbours import lookup_neighbours
from grag_jax.objective._sampling import in_image, pixel_lookup, sample_bilinear
from grag_jax.objective._silhouette import (
    boundary_mean_abs,
    contour_and_depth,
    contour_depth,
    object_contour,
    object_outline,
    outline_cell_floor,
    outline_offset,
)
from grag_jax.sog import knn_image_gaussians


def test_bilinear_is_exact_on_affine_maps_and_differentiable():
    h, w = 7, 9
    vv, uu = np.mgrid[0:h, 0:w]
    image = jnp.asarray(2.0 * uu - 3.0 * vv + 1.0)
    uv = jnp.array([[1.3, 2.7], [0.0, 0.0], [7.9, 5.2], [8.0, 6.0]])
    np.testing.assert_allclose(
        np.asarray(sample_bilinear(image, uv)), 2 * uv[:, 0] - 3 * uv[:, 1] + 1, rtol=1e-12
    )
    check_grads(
        lambda p: sample_bilinear(image, p), (jnp.array([[1.3, 2.7], [4.2, 3.6]]),), order=1
    )
    # outside the image: the nearest border value, finite gradient
    out = sample_bilinear(image, jnp.array([[-5.0, 20.0]]))
    assert float(out[0]) == float(image[h - 1, 0])
    g = jax.grad(lambda p: sample_bilinear(image, p).sum())(jnp.array([[-5.0, 20.0]]))
    assert np.all(np.isfinite(np.asarray(g)))


def test_pixel_lookup_and_in_image_round_to_nearest_pixel():
    mask = jnp.zeros((4, 5), bool).at[2, 3].set(True)
    uv = jnp.array([[3.4, 1.6], [2.6, 2.4], [-0.6, 0.0], [4.4, 3.4], [4.6, 0.0]])
    assert np.asarray(pixel_lookup(mask, uv)).tolist() == [True, True, False, False, False]
    assert np.asarray(in_image(uv, 4, 5)).tolist() == [True, True, False, True, False]


def test_signed_distance_transform_of_a_disk():
    h, w, r = 64, 80, 15.0
    vv, uu = np.mgrid[0:h, 0:w]
    dist = np.hypot(uu - 40.0, vv - 30.0)
    mask = dist <= r
    sdt = signed_distance_transform(mask)
    assert sdt.dtype == np.float32
    assert np.all(sdt[mask] < 0) and np.all(sdt[~mask] > 0)
    assert np.abs(sdt).min() == pytest.approx(0.5)
    # the zero level set is the disk's edge to within a pixel
    np.testing.assert_allclose(sdt[~mask], (dist - r)[~mask], atol=1.0)
    np.testing.assert_allclose(sdt[mask], (dist - r)[mask], atol=1.0)


def test_signed_distance_transform_degenerate_masks():
    assert np.all(signed_distance_transform(np.zeros((5, 6), bool)) == 0)
    full = signed_distance_transform(np.ones((5, 6), bool))
    assert np.all(full < 0) and full[2, 3] == pytest.approx(-2.5)
    with pytest.raises(ValueError, match="2D mask"):
        signed_distance_transform(np.zeros((2, 3, 4), bool))


def test_pointmap_median_ignores_invalid_depth():
    depth = np.array([[0.0, 1.0, 2.0], [np.nan, 3.0, 10.0]])
    mask = np.array([[True, True, True], [True, True, False]])
    assert pointmap_median_depths(depth, mask) == (2.0, True)
    assert pointmap_median_depths(depth, np.zeros_like(mask)) == (0.0, False)


def test_neighbour_table_matches_exact_knn_at_cell_centres_and_nearby():
    rng = np.random.default_rng(0)
    m, k, cell, h, w = 300, 16, 8, 96, 128
    means = rng.uniform([0, 0], [w, h], size=(m, 2))
    valid = np.ones(m, bool)
    valid[-20:] = False
    table = build_neighbour_table(means, valid, h, w, k=k, cell=cell)
    assert table.shape == (12, 16, k)
    centre = np.array([[3 * cell + cell / 2 - 0.5, 5 * cell + cell / 2 - 0.5]])
    exact, _ = knn_image_gaussians(centre, means, valid, k=k)
    got = lookup_neighbours(table, jnp.asarray(centre), cell)
    # ranked by distance to the block: all but the farthest member or two are the exact set
    assert len(set(np.asarray(got[0]).tolist()) & set(np.asarray(exact[0]).tolist())) >= k - 2
    inside = np.flatnonzero(valid & (np.abs(means - centre).max(axis=1) <= cell / 2))
    assert set(inside.tolist()) <= set(np.asarray(got[0]).tolist())
    assert np.all(valid[np.asarray(table)])
    # random queries: most of the exact set is found (only the fringe differs)
    q = rng.uniform([0, 0], [w, h], size=(50, 2))
    exact, _ = knn_image_gaussians(q, means, valid, k=k)
    got = lookup_neighbours(table, jnp.asarray(q), cell)
    overlap = np.mean(
        [
            len(set(a) & set(b)) / k
            for a, b in zip(np.asarray(exact).tolist(), np.asarray(got).tolist(), strict=True)
        ]
    )
    assert overlap > 0.8


def test_neighbour_table_with_few_valid_gaussians_points_to_padding():
    means = np.array([[5.0, 5.0], [20.0, 5.0], [0.0, 0.0], [0.0, 0.0]])
    valid = np.array([True, True, False, False])
    table = build_neighbour_table(means, valid, 16, 32, k=4, cell=8)
    assert table.shape == (2, 4, 4)
    assert np.all(np.sort(table[..., :2], axis=-1) == [0, 1])
    assert np.all(~valid[table[..., 2:]])
    empty = build_neighbour_table(means, np.zeros(4, bool), 16, 32, k=4, cell=8)
    assert np.all(empty == 0)


def test_neighbour_table_with_a_margin_equals_the_full_table_near_the_gaussians():
    rng = np.random.default_rng(4)
    m, k, cell, h, w = 200, 16, 8, 240, 320
    means = rng.uniform([120, 80], [180, 140], size=(m, 2))  # a patch of the image
    valid = np.ones(m, bool)
    valid[-10:] = False
    means[-10:] = 0.0  # padding: not part of the extent
    full = build_neighbour_table(means, valid, h, w, k=k, cell=cell)
    margin = 20.0
    part = build_neighbour_table(means, valid, h, w, k=k, cell=cell, margin=margin)
    assert part.shape == full.shape
    assert np.all(valid[part])
    lo, hi = means[valid].min(0) - margin, means[valid].max(0) + margin
    # Blocks overlapping the extent plus margin: the same lists (in any order).
    cols = np.arange(w // cell)
    rows = np.arange(h // cell)
    near_c = ((cols + 1) * cell - 0.5 > lo[0]) & (cols * cell - 0.5 <= hi[0])
    near_r = ((rows + 1) * cell - 0.5 > lo[1]) & (rows * cell - 0.5 <= hi[1])
    near = near_r[:, None] & near_c[None, :]
    assert 0 < near.sum() < near.size // 4
    same = np.all(np.sort(full, -1) == np.sort(part, -1), axis=-1)
    assert np.all(same[near])
    # Beyond it a block takes the nearest computed block's list.
    r_in, c_in = np.flatnonzero(near_r), np.flatnonzero(near_c)
    assert np.array_equal(part[0, 0], part[r_in[0], c_in[0]])
    assert np.array_equal(part[-1, 5], part[r_in[-1], c_in[0]])
    assert not np.all(same)  # the far blocks' exact lists differ: the margin did something
    with pytest.raises(ValueError, match="margin"):
        build_neighbour_table(means, valid, h, w, k=k, cell=cell, margin=-1.0)


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_order_statistics_equal_a_stable_sort(dtype):
    rng = np.random.default_rng(3)
    # signs, zeros, ties and extreme magnitudes: the key order must be the float order
    x = np.concatenate([rng.normal(size=300) * 10.0 ** rng.integers(-30, 30, 300), [0.0] * 5])
    x = np.concatenate([x, x[:40], [np.inf, -np.inf, 1e-40, -1e-40]]).astype(dtype)
    ranks = np.array([0, 1, 17, len(x) // 2, len(x) - 2, len(x) - 1])
    got = np.asarray(order_statistics(jnp.asarray(x), jnp.asarray(ranks)))
    stable = np.argsort(x, kind="stable")
    np.testing.assert_array_equal(x[got], x[stable[ranks]])
    # ties resolve to the first index, as the stable sort does
    first = [int(np.flatnonzero(x == x[stable[r]])[0]) for r in ranks]
    np.testing.assert_array_equal(got, first)
    # masked entries rank last, whatever their value
    mask = np.arange(len(x)) % 3 != 0
    sub = np.flatnonzero(mask)[np.argsort(x[mask], kind="stable")]
    got = np.asarray(order_statistics(jnp.asarray(x), jnp.asarray([0, 5, mask.sum() - 1]), mask))
    np.testing.assert_array_equal(x[got], x[sub[[0, 5, mask.sum() - 1]]])


def test_masked_median_matches_numpy_and_is_safe_when_empty():
    x = jnp.array([5.0, 1.0, 4.0, 2.0, 9.0, 7.0])
    for mask in ([1, 1, 1, 1, 1, 1], [1, 0, 1, 1, 0, 1], [0, 0, 0, 1, 0, 0]):
        m = np.asarray(mask, bool)
        med, has = masked_median(x, jnp.asarray(m))
        assert bool(has) and float(med) == np.median(np.asarray(x)[m])
    med, has = masked_median(x, jnp.zeros(6, bool))
    assert float(med) == 0.0 and not bool(has)
    g = jax.grad(lambda v: masked_median(v, jnp.zeros(6, bool))[0])(x)
    assert np.all(np.asarray(g) == 0)
    m = jnp.asarray([1, 0, 1, 1, 0, 1], bool)
    check_grads(jax.jit(lambda v: masked_median(v, m)[0]), (x,), order=1)
    # falls back to all visible points when none is in the mask
    med, has = rendered_median_depth(x, jnp.ones(6, bool), jnp.zeros(6, bool))
    assert bool(has) and float(med) == np.median(np.asarray(x))


def test_object_contour_selects_the_rim_of_a_projected_disk():
    rng = np.random.default_rng(1)
    # projected centres of a sphere's surface samples: a filled disk, dense at the rim
    p = rng.normal(size=(2000, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    uv = jnp.asarray(50.0 * p[:, :2] + 100.0)
    ok = jnp.ones(2000, bool).at[:10].set(False)
    contour = np.asarray(object_contour(uv, ok, grid=24))
    r = np.hypot(p[:, 0], p[:, 1])
    assert contour.sum() > 50
    assert np.all(r[contour] > 0.75)
    assert not np.any(contour[:10])
    # nearly all of the outermost points are found
    outer = (r > 0.99) & np.asarray(ok)
    assert contour[outer].mean() > 0.9
    # nothing valid: nothing selected, finite
    assert not np.any(np.asarray(object_contour(uv, jnp.zeros(2000, bool))))


def test_a_cell_floor_closes_the_holes_of_a_sparse_footprint():
    # Evenly spread samples of a compact footprint (a jittered 4 px lattice over a disc of
    # radius 60): 61 cells over its 120 px are 2 px wide, finer than the samples' spacing,
    # and the empty cells inside make interior samples contour points.
    rng = np.random.default_rng(4)
    g = np.arange(-60.0, 61.0, 4.0)
    uu, vv = np.meshgrid(g, g, indexing="xy")
    p = np.stack([uu.ravel(), vv.ravel()], -1) + rng.uniform(-1.5, 1.5, size=(g.size**2, 2))
    p = p[np.hypot(*p.T) < 60.0]
    uv, ok = jnp.asarray(p + 100.0), jnp.ones(p.shape[0], bool)
    inward = 60.0 - np.hypot(*p.T)
    fine, fine_depth = contour_and_depth(uv, ok, 64)
    fine = np.asarray(fine)
    assert np.sum(fine & (inward > 12.0)) > 10  # holes: contour far inside the outline
    # 6 px cells (1.5 spacings): the contour is the rim, two cells deep at most, and the
    # outline estimate lies within half a pixel of the true outline (2.7 px inside without).
    contour, depth = contour_and_depth(uv, ok, 64, min_cell=6.0)
    floored = np.asarray(contour)
    assert floored.sum() > 100 and not np.any(floored & (inward > 12.0))
    lag = np.median(inward[floored] - np.asarray(depth)[floored])
    assert abs(lag) < 0.6 < np.median(inward[fine] - np.asarray(fine_depth)[fine])
    np.testing.assert_array_equal(np.asarray(object_contour(uv, ok, 64, min_cell=6.0)), floored)
    # The depth's derivative on the coarser cells matches central differences (float64).
    fd_check(lambda x: contour_and_depth(x, ok, 64, min_cell=6.0)[1].sum(), uv, seed=1)
    # A floor below the grid's own cell changes nothing; a huge one leaves one cell, all of
    # it boundary.
    np.testing.assert_array_equal(np.asarray(object_contour(uv, ok, 64, min_cell=1.0)), fine)
    assert np.asarray(object_contour(uv, ok, 64, min_cell=1e4)).all()
    # object_outline passes the floor through, under jit with a traced floor
    mask = jnp.zeros((200, 200), bool)
    keep, _ = jax.jit(lambda c: object_outline(uv, ok, mask, 64, min_cell=c))(6.0)
    np.testing.assert_array_equal(np.asarray(keep), floored)


def test_the_cell_floor_is_the_sample_radius_seen_at_the_mean_depth():
    K = jnp.asarray([[500.0, 0, 320], [0, 700.0, 240], [0, 0, 1]])
    z = jnp.asarray([0.5, 1.5, 9.0, -1.0])
    front = jnp.asarray([True, True, False, False])
    floor = outline_cell_floor(K, z, front, 0.004, 1.5)
    np.testing.assert_allclose(float(floor), 1.5 * 600.0 * 0.004 / 1.0, rtol=1e-6)
    # nothing in front of the camera: finite (depth 1); no derivative (a discrete choice)
    none = outline_cell_floor(K, z, jnp.zeros(4, bool), 0.004, 1.5)
    np.testing.assert_allclose(float(none), 1.5 * 600.0 * 0.004, rtol=1e-6)
    grad = jax.grad(lambda zz, r: outline_cell_floor(K, zz, front, r, 1.5), argnums=(0, 1))(
        z, 0.004
    )
    assert np.all(np.asarray(grad[0]) == 0.0) and float(grad[1]) == 0.0
    batched = jax.vmap(lambda zz: outline_cell_floor(K, zz, front, 0.004, 1.5))(
        jnp.stack([z, 2.0 * z])
    )
    np.testing.assert_allclose(np.asarray(batched), [float(floor), float(floor) / 2], rtol=1e-6)


def test_contour_depth_is_the_distance_to_the_outline():
    # A 1 px lattice filling the square [0, 40]^2: away from the corners the outline of a
    # contour point is the lattice's outer row along the axis normal to its edge.
    g = np.arange(41.0)
    uu, vv = np.meshgrid(g, g, indexing="xy")
    uv = jnp.asarray(np.stack([uu.ravel(), vv.ravel()], -1))
    ok = jnp.ones(uv.shape[0], bool)
    contour = np.asarray(object_contour(uv, ok, grid=12))  # 4.4 px cells: 3 rows deep
    depth = np.asarray(contour_depth(uv, ok, grid=12))
    to_edge = np.minimum.reduce([uu.ravel(), vv.ravel(), 40 - uu.ravel(), 40 - vv.ravel()])
    along = contour & (np.minimum(uu.ravel(), 40 - uu.ravel()) > 6) & (to_edge < 6)
    assert along.sum() > 40 and to_edge[along].max() > 0  # the band is deeper than one row
    np.testing.assert_allclose(depth[along], to_edge[along], atol=1e-9)
    assert np.all(depth >= 0) and np.all(np.isfinite(depth))
    both = contour_and_depth(uv, ok, grid=12)  # one grid for both: the same answers
    np.testing.assert_array_equal(np.asarray(both[0]), contour)
    np.testing.assert_array_equal(np.asarray(both[1]), depth)
    # Random samples of a disc of radius 50: the offset halves the contour's inward bias
    # (what is left is the gap between the outermost samples and the true outline).
    rng = np.random.default_rng(0)
    p = rng.uniform(-1, 1, size=(6000, 2))
    p = p[np.hypot(*p.T) < 1][:1500] * 50.0
    uv, ok = jnp.asarray(p + 100.0), jnp.ones(1500, bool)
    rim = np.asarray(object_contour(uv, ok, grid=48))
    inward = 50.0 - np.hypot(*p.T)
    depth = np.asarray(contour_depth(uv, ok, grid=48))
    assert np.median(inward[rim] - depth[rim]) < 0.6 * np.median(inward[rim])


def test_contour_depth_gradient_moves_the_outline_and_is_finite_without_points():
    rng = np.random.default_rng(2)
    uv = jnp.asarray(rng.uniform(0, 30, size=(200, 2)))
    ok = jnp.ones(200, bool)
    # A shift of the whole footprint leaves every depth unchanged: zero derivative along it.
    jac = jax.jacobian(lambda x: contour_depth(x, ok, 16))(uv)
    np.testing.assert_allclose(np.asarray(jac.sum(axis=1)), 0.0, atol=1e-12)
    # Along a random direction (no outermost point or normal switches there) it matches
    # central differences.
    fd_check(lambda x: contour_depth(x, ok, 16).sum(), uv, seed=0)
    none = np.asarray(contour_depth(uv, jnp.zeros(200, bool), 16))
    assert np.all(none == 0.0)
    one = np.asarray(contour_depth(uv, jnp.zeros(200, bool).at[3].set(True), 16))
    assert np.all(one == 0.0)
    # jit and eager agree; a batch of footprints equals a loop over them
    batch = jnp.stack([uv, uv[::-1] * 0.5])
    eager = [np.asarray(contour_depth(b, ok, 16)) for b in batch]
    mapped = np.asarray(jax.jit(jax.vmap(lambda b: contour_depth(b, ok, 16)))(batch))
    np.testing.assert_allclose(mapped, np.stack(eager), atol=1e-12)


def test_object_outline_keeps_the_visible_contour_the_term_compares():
    # A disc of samples, its left half under a hand mask and its right edge off the image.
    rng = np.random.default_rng(3)
    p = rng.uniform(-1, 1, size=(4000, 2))
    p = p[np.hypot(*p.T) < 1][:1200] * 20.0
    uv = jnp.asarray(p + np.array([40.0, 25.0]))
    front = jnp.ones(uv.shape[0], bool).at[0].set(False)
    h, w = 50, 58  # columns beyond 57.5 are outside the image
    vv, uu = np.mgrid[0:h, 0:w]
    hand_sdt = jnp.asarray(uu - 30.5, jnp.float64)  # the hand covers columns 0-30
    contour, depth = contour_and_depth(uv, front, 32)
    hand_mask = hand_sdt < 0
    keep, keep_depth = object_outline(uv, front, hand_mask, 32)
    col = np.round(np.asarray(uv[:, 0]))
    keep, contour = np.asarray(keep), np.asarray(contour)
    visible = contour & (col > 30) & (col <= w - 1)
    np.testing.assert_array_equal(keep, visible)
    assert visible.sum() > 20 and (contour & (col <= 30)).sum() > 20  # both halves exercised
    assert (contour & (col > w - 1)).sum() > 0
    np.testing.assert_array_equal(np.asarray(keep_depth), np.asarray(depth))
    # Without the gate the contour under the hand counts too; without the offset depth is 0.
    ungated, _ = object_outline(uv, front, hand_mask, 32, visibility_gate=False)
    np.testing.assert_array_equal(np.asarray(ungated), contour & (col <= w - 1))
    plain, zero = object_outline(uv, front, hand_mask, 32, offset=False)
    np.testing.assert_array_equal(
        np.asarray(plain), np.asarray(object_contour(uv, front, 32)) & (col > 30) & (col <= w - 1)
    )
    assert zero == 0.0
    # The residual: Phi read bilinearly plus the point's depth (inside the image, where the
    # bilinear read is exact on an affine map).
    sdt = jnp.asarray(uu - 40.25, jnp.float64)
    phi = np.asarray(outline_offset(sdt, uv, depth))
    expected = np.asarray(uv[:, 0] - 40.25 + depth)
    inside = np.asarray(uv[:, 0]) <= w - 1
    np.testing.assert_allclose(phi[inside], expected[inside], atol=1e-9)


def test_boundary_mean_abs_values_and_gradients():
    h, w = 20, 30
    vv, uu = np.mgrid[0:h, 0:w]
    sdt = jnp.asarray(uu - 10.5, jnp.float64)
    uv = jnp.array([[12.0, 5.0], [8.0, 6.0], [15.0, 3.0]])
    wts = jnp.array([1.0, 1.0, 0.0])
    np.testing.assert_allclose(float(boundary_mean_abs(sdt, uv, wts)), 2.0, atol=1e-3)
    # a point 1.5 px inside the outline is compared 1.5 px further out
    deeper = boundary_mean_abs(sdt, uv, wts, jnp.array([0.0, 1.5, 0.0]))
    np.testing.assert_allclose(float(deeper), (1.5 + 1.0) / 2, atol=1e-3)
    assert float(boundary_mean_abs(sdt, uv, jnp.zeros(3))) == 0.0
    fd_check(lambda p: boundary_mean_abs(sdt, p, wts), uv + 0.1)
    g = jax.grad(lambda p: boundary_mean_abs(sdt, p, jnp.zeros(3)))(uv)
    assert np.all(np.asarray(g) == 0)


def test_surface_residual_median_leaves_out_points_hidden_by_the_shape_itself():
    # 44 % visible (residual 0.03 m +- 2 mm: a common depth error), 56 % hidden behind other
    # fingers (residual larger by 1-4 cm): the plain median is off by centimetres.
    rng = np.random.default_rng(0)
    visible = 0.03 + rng.normal(0.0, 0.002, size=170)
    hidden = 0.03 + rng.uniform(0.012, 0.04, size=220)
    res = jnp.asarray(rng.permutation(np.concatenate([visible, hidden])))
    mask = jnp.ones(res.shape, bool).at[:5].set(False)
    value, has = surface_residual_median(res, mask, 0.01)
    assert bool(has)
    np.testing.assert_allclose(float(value), np.median(visible), atol=5e-4)
    plain, _ = surface_residual_median(res, mask, 0.0)
    assert float(plain) > np.median(visible) + 0.005
    np.testing.assert_allclose(float(plain), float(masked_median(res, mask)[0]), atol=0)
    # Without hidden points it is the plain median's neighbour; nothing selected gives 0.
    clean = jnp.asarray(visible)
    np.testing.assert_allclose(
        float(surface_residual_median(clean, jnp.ones(170, bool), 0.01)[0]),
        np.median(visible),
        atol=3e-4,
    )
    none = surface_residual_median(res, jnp.zeros(res.shape, bool), 0.01)
    assert float(none[0]) == 0.0 and not bool(none[1])
    # The gradient reaches the middle element(s) only, as through a sort; jit = eager and
    # vmap = loop.
    fd_check(lambda r: surface_residual_median(r, mask, 0.01)[0], res, seed=1)
    grad = np.asarray(jax.grad(lambda r: surface_residual_median(r, mask, 0.01)[0])(res))
    assert 1 <= np.count_nonzero(grad) <= 2 and np.isclose(grad.sum(), 1.0)
    batch = jnp.stack([res, res[::-1]])
    looped = [float(surface_residual_median(b, mask, 0.01)[0]) for b in batch]
    mapped = jax.jit(jax.vmap(lambda b: surface_residual_median(b, mask, 0.01)[0]))(batch)
    np.testing.assert_allclose(np.asarray(mapped), looped, atol=1e-12)


def _largest_fan_gap(uv, fans):
    """The widest direction around each vertex that none of its projected fan's triangles
    covers (radians; 0: the fan surrounds the vertex), by the union of angular intervals."""
    gaps = np.zeros(len(uv))
    for i, row in enumerate(fans):
        intervals = []
        for b, c in row:
            if b == c:
                continue
            ea, eb = uv[b] - uv[i], uv[c] - uv[i]
            sweep = np.arctan2(ea[0] * eb[1] - ea[1] * eb[0], ea @ eb)
            if sweep == 0.0:
                continue
            start = np.arctan2(ea[1], ea[0]) + min(sweep, 0.0)
            start %= 2 * np.pi
            end = start + abs(sweep)
            intervals += [(start, min(end, 2 * np.pi))]
            if end > 2 * np.pi:
                intervals += [(0.0, end - 2 * np.pi)]
        if not intervals:
            gaps[i] = 2 * np.pi
            continue
        intervals.sort()
        widest, reach = intervals[0][0], intervals[0][1]
        for start, end in intervals[1:]:
            widest = max(widest, start - reach)
            reach = max(reach, end)
        gaps[i] = max(widest, 2 * np.pi - reach)
    return gaps


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fan_outline_finds_the_vertices_whose_projected_fan_leaves_a_gap(seed):
    import trimesh

    from grag_jax.geometry import vertex_fans
    from grag_jax.objective import fan_outline

    rng = np.random.default_rng(seed)
    # A rough tube (a finger): a capsule with radial noise, seen from a random direction.
    mesh = trimesh.creation.capsule(height=0.06, radius=0.01, count=[16, 16])
    v = np.asarray(mesh.vertices).copy()
    v[:, :2] *= 1.0 + rng.uniform(-0.1, 0.1, size=(len(v), 1))
    axis = rng.normal(size=3)
    angle = np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    k /= angle
    rot = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
    cam = v @ rot.T + [0.0, 0.0, 0.3]
    uv = 600.0 * cam[:, :2] / cam[:, 2:] + 320.0
    fans = vertex_fans(mesh.faces, len(v))
    gap = _largest_fan_gap(uv, fans)
    found = np.asarray(fan_outline(jnp.asarray(uv), fans))
    clear = gap > 5e-3  # wider than the probes' turn, with room for float32
    covered = gap < 1e-9  # shared edges meet to rounding
    assert clear.sum() > 30 and covered.sum() > 150
    # Only gaps narrower than the probe turn are undecided.
    assert (clear | covered).mean() > 0.97
    np.testing.assert_array_equal(found[clear], True)
    np.testing.assert_array_equal(found[covered], False)
    # float32 (the dtype users run) decides the same; jit = eager.
    found32 = np.asarray(jax.jit(fan_outline)(jnp.asarray(uv, jnp.float32), fans))
    np.testing.assert_array_equal(found32[clear | covered], found[clear | covered])
    # vmap over views = a loop over them.
    views = jnp.stack([jnp.asarray(uv), jnp.asarray(uv[:, ::-1])])
    mapped = np.asarray(jax.vmap(lambda p: fan_outline(p, fans))(views))
    looped = [np.asarray(fan_outline(p, fans)) for p in views]
    np.testing.assert_array_equal(mapped, np.stack(looped))
    # A flat fan around its vertex covers it; with one triangle missing it leaves a gap; a
    # vertex no face uses (padding only) is on no outline.
    square = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    whole = np.array([[[1, 2], [2, 3], [3, 4], [4, 1]]] + [[[i, i]] * 4 for i in range(1, 5)])
    assert np.asarray(fan_outline(jnp.asarray(square), whole)).tolist() == [False] * 5
    part = whole.copy()
    part[0, 3] = 0
    assert np.asarray(fan_outline(jnp.asarray(square), part)).tolist()[0]


def _in_union(points, triangles):
    """Whether each point lies in some triangle (barycentric coordinates, all positive)."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    m = np.stack([b - a, c - a], axis=-1)  # [F, 2, 2]
    ok = np.abs(np.linalg.det(m)) > 1e-12
    inv = np.linalg.inv(np.where(ok[:, None, None], m, np.eye(2)))
    rel = points[:, None, :] - a[None]
    st = np.einsum("fij,pfj->pfi", inv, rel)
    inside = (st[..., 0] > 0) & (st[..., 1] > 0) & (st.sum(-1) < 1) & ok[None]
    return inside.any(axis=1)


def _distance_to_union(points, triangles):
    """Distance from each point to the union of the triangles (0 inside)."""
    best = np.full(len(points), np.inf)
    for k in range(3):
        p, q = triangles[:, k], triangles[:, (k + 1) % 3]
        d = q - p
        t = np.clip(np.einsum("pfj,fj->pf", points[:, None] - p, d) / (d * d).sum(-1), 0, 1)
        near = p + t[..., None] * d
        best = np.minimum(best, np.linalg.norm(points[:, None] - near, axis=-1).min(axis=1))
    return np.where(_in_union(points, triangles), 0.0, best)


def test_outline_exposed_drops_the_outline_vertices_another_part_covers():
    import trimesh

    from grag_jax.geometry import vertex_fans
    from grag_jax.objective import fan_outline, outline_exposed

    # Two fingers crossing in the image, one nearer the camera: the outline of the union of
    # their projections is what a mask shows, whatever their depths.
    tube = trimesh.creation.capsule(height=0.06, radius=0.008, count=[12, 12])
    # Vertices along the length too (a capsule's cylinder has two rings).
    v0, f0 = trimesh.remesh.subdivide_to_size(tube.vertices, tube.faces, max_edge=0.004)
    tube = trimesh.Trimesh(v0, f0, process=True)
    v0 = np.asarray(tube.vertices)
    across = v0[:, [2, 1, 0]] * [1.0, 1.0, -1.0]  # along x (rotated about y)
    along = v0[:, [0, 2, 1]] * [1.0, 1.0, -1.0]  # along y (rotated about x)
    verts = np.concatenate([across + [0.0, 0.0, 0.30], along + [0.01, 0.0, 0.26]])
    faces = np.concatenate([tube.faces, tube.faces + len(v0)])
    uv = 600.0 * verts[:, :2] / verts[:, 2:] + 320.0
    fans = vertex_fans(faces, len(verts))
    candidates = np.asarray(fan_outline(jnp.asarray(uv), fans))
    kept = np.asarray(outline_exposed(jnp.asarray(uv), fans, faces, candidates, len(verts)))
    assert not np.any(kept & ~candidates)
    owner = np.repeat([0, 1], len(v0))
    tri_of = [uv[faces[: len(tube.faces)]], uv[faces[len(tube.faces) :]]]
    ring = 1.0 * np.stack([np.cos(np.arange(16) * np.pi / 8), np.sin(np.arange(16) * np.pi / 8)], 1)
    deep, free = np.zeros(len(verts), bool), np.zeros(len(verts), bool)
    for i in np.flatnonzero(candidates):
        other = tri_of[1 - owner[i]]
        deep[i] = _in_union(uv[i] + np.vstack([[0.0, 0.0], ring]), other).all()
        free[i] = _distance_to_union(uv[i][None], other)[0] > 2.0
    assert deep.sum() > 8 and free.sum() > 60, (deep.sum(), free.sum(), candidates.sum())
    # Deep under the other finger: not on the union's outline; well clear of it: kept.
    np.testing.assert_array_equal(kept[deep], False)
    np.testing.assert_array_equal(kept[free], True)
    # float32 and jit decide the same; a budget tests only the first candidates, the rest
    # keep their candidacy; vmap = loop.
    kept32 = jax.jit(outline_exposed, static_argnums=4)(
        jnp.asarray(uv, jnp.float32), fans, faces, candidates, len(verts)
    )
    np.testing.assert_array_equal(np.asarray(kept32)[deep | free], kept[deep | free])
    budget = int(candidates.sum()) // 2
    partial = np.asarray(outline_exposed(jnp.asarray(uv), fans, faces, candidates, budget))
    first = np.flatnonzero(candidates)[:budget]
    rest = np.flatnonzero(candidates)[budget:]
    np.testing.assert_array_equal(partial[first], kept[first])
    np.testing.assert_array_equal(partial[rest], True)
    views = jnp.stack([jnp.asarray(uv), jnp.asarray(uv) + 3.0])
    mapped = jax.vmap(lambda p: outline_exposed(p, fans, faces, candidates, 64))(views)
    looped = [outline_exposed(p, fans, faces, candidates, 64) for p in views]
    np.testing.assert_array_equal(np.asarray(mapped), np.asarray(jnp.stack(looped)))


def test_outline_tests_take_non_finite_pixels_and_empty_candidates():
    import trimesh

    from grag_jax.geometry import vertex_fans
    from grag_jax.objective import fan_outline, outline_exposed

    # A vertex behind the camera may project to a non-finite pixel: it is on no outline,
    # and nothing fails; no candidates, no outline vertices.
    sphere = trimesh.creation.icosphere(1)
    uv = np.asarray(sphere.vertices)[:, :2] * 50.0 + 100.0
    uv[3], uv[5] = np.nan, np.inf
    fans = vertex_fans(sphere.faces, len(uv))
    gaps = np.asarray(fan_outline(jnp.asarray(uv), fans))
    assert gaps.dtype == bool and not gaps[3] and not gaps[5]
    kept = np.asarray(outline_exposed(jnp.asarray(uv), fans, sphere.faces, gaps, 64))
    assert not np.any(kept & ~gaps) and not kept[3] and not kept[5]
    none = outline_exposed(jnp.asarray(uv), fans, sphere.faces, jnp.zeros(len(uv), bool), 64)
    assert not np.any(np.asarray(none))
