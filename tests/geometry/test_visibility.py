"""Occlusion by geometry: a sheet behind a sheet, margins, spacing, a separate occluder set,
dense surface samples against vertices, batching, singularities."""

import jax
import jax.numpy as jnp
import numpy as np

from grag_jax.geometry import occluded_by, occluded_by_nearer, surface_samples


def _two_sheets(spacing_px=4.0, gap=0.05, offset=0.5):
    """Two 10x10 grids of points, the second ``gap`` metres farther and shifted by ``offset``
    spacings (a far point between near ones: the test must leave no holes)."""
    u, v = np.meshgrid(np.arange(10) * spacing_px, np.arange(10) * spacing_px)
    uv = np.stack([u.ravel(), v.ravel()], axis=-1) + 10.0
    uv = np.concatenate([uv, uv + offset * spacing_px])
    depth = np.concatenate([np.full(100, 0.5), np.full(100, 0.5 + gap)])
    return uv, depth


def _inner(uv):
    """The far sheet's points that lie between near points (not past the near sheet's edge)."""
    return np.all(uv[100:] < uv[:100].max(axis=0), axis=-1)


def test_far_sheet_hidden_near_sheet_seen():
    uv, depth = _two_sheets()
    hidden = np.asarray(occluded_by_nearer(uv, depth, np.ones(200, bool), 4.0, 0.01))
    assert not hidden[:100].any()
    assert hidden[100:][_inner(uv)].all()
    # Only nearer by more than the margin: a 5 mm gap hides nothing at a 1 cm margin.
    uv, depth = _two_sheets(gap=0.005)
    assert not np.asarray(occluded_by_nearer(uv, depth, np.ones(200, bool), 4.0, 0.01)).any()


def test_spacing_and_occluders_decide():
    # Told a tenth of the true spacing, the grid's neighbourhoods shrink below the gaps
    # between the near points, and the far points between them are seen.
    uv, depth = _two_sheets(offset=0.5)
    small = occluded_by_nearer(uv, depth, np.ones(200, bool), 0.4, 0.01)
    assert not np.asarray(small)[100:].any()
    # Only occluders cover: without the near sheet among them nothing is hidden.
    occluders = np.r_[np.zeros(100, bool), np.ones(100, bool)]
    assert not np.asarray(occluded_by_nearer(uv, depth, occluders, 4.0, 0.01)).any()
    # A near sheet kept on its left half only hides far points under that half, and none
    # farther right than a spacing beyond it.
    left = uv[:100, 0] < 20.0
    half = np.asarray(occluded_by_nearer(uv, depth, np.r_[left, np.zeros(100, bool)], 4.0, 0.01))
    far_u = uv[100:, 0]
    assert half[100:][(far_u < 20.0) & _inner(uv)].all()
    assert not half[100:][far_u > 20.0 + 4.0].any()


def test_jit_vmap_and_no_gradient():
    uv, depth = _two_sheets()
    args = (jnp.asarray(uv), jnp.asarray(depth), jnp.ones(200, bool))
    eager = occluded_by_nearer(*args, 4.0, 0.01)
    jitted = jax.jit(occluded_by_nearer, static_argnums=(4, 5))(*args, 4.0, 0.01)
    np.testing.assert_array_equal(np.asarray(eager), np.asarray(jitted))
    depths = jnp.stack([args[1], args[1][::-1]])
    spacings = jnp.asarray([4.0, 2.0])
    batched = jax.vmap(lambda d, s: occluded_by_nearer(args[0], d, args[2], s, 0.01))(
        depths, spacings
    )
    for k in range(2):
        one = occluded_by_nearer(args[0], depths[k], args[2], spacings[k], 0.01)
        np.testing.assert_array_equal(np.asarray(batched[k]), np.asarray(one))
    f = lambda d: jnp.sum(jnp.where(occluded_by_nearer(args[0], d, args[2], 4.0, 0.01), d, 0))
    g = jax.grad(f)(args[1])  # gradient through the selected values only, none through the test
    np.testing.assert_array_equal(np.asarray(g), np.asarray(eager, float))


def test_singular_inputs_stay_defined():
    # Coincident points, depths behind the camera (they cover nothing), NaN, a zero spacing,
    # points far off the grid: a boolean answer, nobody hides itself, NaN is never covered.
    uv = np.zeros((5, 2))
    depth = np.array([0.0, -1.0, 0.5, np.nan, 0.2])
    zero = np.asarray(occluded_by_nearer(uv, depth, np.ones(5, bool), 0.0, 0.01))
    assert zero.dtype == bool and not zero.any()
    hidden = np.asarray(occluded_by_nearer(uv, depth, np.ones(5, bool), 1.0, 0.01))
    np.testing.assert_array_equal(hidden, [False, False, True, False, False])
    uv = np.array([[0.0, 0.0], [1e12, 1e12], [np.nan, 0.0]])
    far = np.asarray(occluded_by_nearer(uv, np.array([0.1, 1.0, 1.0]), np.ones(3, bool), 1.0, 0))
    np.testing.assert_array_equal(far, [False, False, False])


def _sheet_mesh(n=5, step=0.01):
    """A flat square sheet of ``n x n`` vertices ``step`` metres apart, two triangles a cell."""
    x, y = np.meshgrid(np.arange(n) * step, np.arange(n) * step)
    vertices = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=-1)
    corner = np.asarray([r * n + c for r in range(n - 1) for c in range(n - 1)])
    lower = np.stack([corner, corner + 1, corner + n], axis=-1)
    upper = np.stack([corner + 1, corner + n + 1, corner + n], axis=-1)
    return vertices, np.concatenate([lower, upper])


def test_separate_occluders_and_dense_samples_hug_the_outline():
    # A near sheet (edges of 1 cm, 10 px in the image) over a wide far plane of test points
    # every 2 px. Seen through its vertices (spacing one edge) the z-buffer spreads the sheet
    # about an edge past its outline; through surface samples (a third of an edge) only a
    # third as far, and every far point under the sheet is hidden either way.
    vertices, faces = _sheet_mesh()
    idx, w = surface_samples(faces, 3)
    samples = np.einsum("sk,skd->sd", w, vertices[idx])
    px = lambda p: 100.0 + 1000.0 * p[:, :2]  # 10 px per centimetre, sheet at 100..140 px
    u, v = np.meshgrid(np.arange(70.0, 171.0, 2.0), np.arange(70.0, 171.0, 2.0))
    far_uv = np.stack([u.ravel(), v.ravel()], axis=-1)
    far_depth = np.full(len(far_uv), 0.6)
    # Outside the sheet's outline, how far (pixels) from its edge.
    outside = np.max(np.maximum(100.0 - far_uv, far_uv - 140.0), axis=-1)
    under = outside < 0
    near = np.full(25, 0.5)
    coarse = np.asarray(
        occluded_by(far_uv, far_depth, px(vertices), near, np.ones(25, bool), 10.0, 0.01)
    )
    dense = np.asarray(
        occluded_by(
            far_uv,
            far_depth,
            px(samples),
            np.full(len(samples), 0.5),
            np.ones(len(samples), bool),
            10.0 / 3,
            0.01,
        )
    )
    assert coarse[under].all() and dense[under].all()
    reach = lambda hidden: outside[hidden].max()  # farthest hidden point past the outline
    assert reach(dense) <= 10.0 / 3
    assert reach(coarse) >= 2 * 10.0 / 3
    # The same call with the points as their own occluders is `occluded_by_nearer`.
    uv, depth = _two_sheets()
    np.testing.assert_array_equal(
        np.asarray(occluded_by(uv, depth, uv, depth, np.ones(200, bool), 4.0, 0.01)),
        np.asarray(occluded_by_nearer(uv, depth, np.ones(200, bool), 4.0, 0.01)),
    )


def test_a_shape_wider_than_the_grid_is_tested_everywhere():
    # 40 x 40 spacings would need 80 cells a side at half a spacing: on a 32-cell grid the
    # cells grow instead of the far points beyond the 32nd cell counting as seen.
    uv, depth = _two_sheets(spacing_px=4.0)
    big = np.concatenate([uv[:100] * 4.0, uv[100:] * 4.0])
    hidden = np.asarray(occluded_by_nearer(big, depth, np.ones(200, bool), 16.0, 0.01, grid=32))
    assert not hidden[:100].any()
    assert hidden[100:][_inner(big)].all()
    # No valid occluder at all: nothing is covered, and nothing is NaN.
    none = occluded_by(uv, depth, uv, depth, np.zeros(200, bool), 4.0, 0.01)
    assert not np.asarray(none).any()
