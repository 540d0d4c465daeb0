"""Self-occlusion by geometry: a sheet behind a sheet, margins, spacing, batching, singularities."""

import jax
import jax.numpy as jnp
import numpy as np

from grag_jax.geometry import occluded_by_nearer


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
