"""Vertex normals, mean edge length and surface samples: known meshes, host and JAX agree,
gradients, singular points."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh
from jax.test_util import check_grads

from grag_jax.geometry import mean_edge_length, surface_samples, vertex_fans, vertex_normals


@pytest.fixture(scope="module")
def box():
    mesh = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    # A vertex no face uses: its normal is zero, and so is its gradient.
    vertices = np.vstack([np.asarray(mesh.vertices), [[5.0, 5.0, 5.0]]])
    return vertices, np.asarray(mesh.faces)


def test_box_corners_point_outwards(box):
    vertices, faces = box
    n = vertex_normals(vertices, faces)
    assert isinstance(n, np.ndarray) and n.dtype == np.float64
    corners = vertices[:-1]
    # Each corner's normal lies in its own octant, of unit length.
    assert np.all(np.sign(n[:-1]) == np.sign(corners))
    np.testing.assert_allclose(np.linalg.norm(n[:-1], axis=1), 1.0, rtol=1e-12)
    np.testing.assert_array_equal(n[-1], 0.0)


def test_host_and_jax_agree_and_jit_and_vmap(box):
    vertices, faces = box
    host = vertex_normals(vertices, faces)
    traced = jax.jit(vertex_normals)(jnp.asarray(vertices), faces)
    assert isinstance(traced, jax.Array)
    np.testing.assert_allclose(np.asarray(traced), host, atol=1e-12)
    eager = vertex_normals(jnp.asarray(vertices), faces)
    np.testing.assert_allclose(np.asarray(eager), np.asarray(traced), atol=1e-12)
    rng = np.random.default_rng(0)
    stack = jnp.asarray(vertices[None] + 0.05 * rng.normal(size=(3, *vertices.shape)))
    batched = jax.vmap(lambda v: vertex_normals(v, faces))(stack)
    for k in range(3):
        np.testing.assert_allclose(
            np.asarray(batched[k]), vertex_normals(np.asarray(stack[k]), faces), atol=1e-12
        )


def test_gradients_match_finite_differences_and_stay_finite(box):
    vertices, faces = box
    rng = np.random.default_rng(1)
    v = jnp.asarray(vertices + 0.05 * rng.normal(size=vertices.shape))
    weights = jnp.asarray(rng.normal(size=vertices.shape))
    f = lambda x: jnp.sum(vertex_normals(x, faces) * weights)
    check_grads(jax.jit(f), (v,), order=1, modes=("rev", "fwd"), eps=1e-6, atol=1e-6, rtol=1e-6)
    g = jax.grad(f)(v)
    assert np.all(np.isfinite(np.asarray(g)))
    np.testing.assert_array_equal(np.asarray(g[-1]), 0.0)  # the unused vertex


def test_float32_follows_float64(box):
    vertices, faces = box
    rng = np.random.default_rng(2)
    v64 = vertices + 0.05 * rng.normal(size=vertices.shape)
    weights = rng.normal(size=vertices.shape)
    f = lambda x, w: jnp.sum(vertex_normals(x, faces) * w)
    g64 = jax.grad(f)(jnp.asarray(v64), jnp.asarray(weights))
    g32 = jax.grad(f)(jnp.asarray(v64, jnp.float32), jnp.asarray(weights, jnp.float32))
    assert g32.dtype == jnp.float32 and np.all(np.isfinite(np.asarray(g32)))
    np.testing.assert_allclose(np.asarray(g32), np.asarray(g64), rtol=1e-3, atol=1e-4)


def test_mean_edge_length_host_jax_gradient_and_degenerate_face():
    # Unit right triangle: edges 1, 1, sqrt(2); a degenerate face (three equal vertices) adds
    # three zero edges, which must keep the gradient finite.
    vertices = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [2.0, 2.0, 2.0]])
    faces = np.array([[0, 1, 2], [3, 3, 3]])
    host = mean_edge_length(vertices, faces)
    np.testing.assert_allclose(host, (2.0 + np.sqrt(2.0)) / 6.0, rtol=1e-12)
    v = jnp.asarray(vertices)
    np.testing.assert_allclose(
        float(jax.jit(lambda x: mean_edge_length(x, faces))(v)), host, rtol=1e-12
    )
    np.testing.assert_allclose(float(mean_edge_length(v, faces)), host, rtol=1e-12)
    stack = jnp.stack([v, 2.0 * v])
    np.testing.assert_allclose(np.asarray(mean_edge_length(stack, faces)), [host, 2 * host])
    g = jax.grad(mean_edge_length)(v, faces)
    assert np.all(np.isfinite(np.asarray(g)))
    np.testing.assert_array_equal(np.asarray(g[3]), 0.0)
    rng = np.random.default_rng(3)
    moved = jnp.asarray(vertices[:3] + 0.1 * rng.normal(size=(3, 3)))
    check_grads(lambda x: mean_edge_length(x, faces[:1]), (moved,), order=1, eps=1e-6)
    g32 = jax.grad(mean_edge_length)(moved.astype(jnp.float32), faces[:1])
    g64 = jax.grad(mean_edge_length)(moved, faces[:1])
    np.testing.assert_allclose(np.asarray(g32), np.asarray(g64), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("level", [1, 2, 3, 4])
def test_surface_samples_cover_each_face_once(box, level):
    vertices, faces = box
    idx, w = surface_samples(faces, level)
    assert idx.dtype == np.int32 and w.dtype == np.float64 and idx.shape == w.shape
    num_edges = len(np.unique(np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0))
    inner = (level - 1) * (level - 2) // 2
    assert len(idx) == 8 + (level - 1) * num_edges + inner * len(faces)  # the unused vertex: none
    np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=1e-12)
    assert np.all(w >= 0)
    points = np.einsum("sk,skd->sd", w, vertices[idx])
    # Stored once (no two samples coincide) and on the surface of the 2x2x2 cube.
    assert len(np.unique(np.round(points, 9), axis=0)) == len(points)
    np.testing.assert_allclose(np.max(np.abs(points), axis=1), 1.0, rtol=1e-12)
    # The samples of one face are its barycentric grid: the nearest neighbour of a sample is
    # at most an edge over ``level`` away (the cube's edges are 2 and 2 sqrt 2).
    gaps = np.linalg.norm(points[:, None] - points[None], axis=-1) + np.eye(len(points)) * 9
    assert gaps.min(axis=1).max() <= 2.0 / level + 1e-9
    # Linear in the vertices: evaluated on JAX arrays it is differentiable, gradient = weights.
    f = lambda v: jnp.einsum("sk,skd->sd", jnp.asarray(w), v[jnp.asarray(idx)]).sum()
    g = jax.grad(f)(jnp.asarray(vertices))
    counts = np.zeros(len(vertices))
    np.add.at(counts, idx.ravel(), w.ravel())
    np.testing.assert_allclose(np.asarray(g), np.repeat(counts[:, None], 3, axis=1), rtol=1e-12)


def test_surface_samples_refuse_a_bad_level_and_take_no_faces():
    for bad in (0, -1, 1.5):
        with pytest.raises(ValueError, match="level must be a positive integer"):
            surface_samples(np.array([[0, 1, 2]]), bad)
    idx, w = surface_samples(np.zeros((0, 3), int), 3)
    assert idx.shape == (0, 3) and w.shape == (0, 3)


def test_vertex_fans_list_each_face_opposite_its_vertex_in_winding_order(box):
    vertices, faces = box
    num = len(vertices)
    fans = vertex_fans(faces, num)
    assert fans.dtype == np.int32 and fans.shape[:1] == (num,) and fans.shape[2] == 2
    for i in range(num):
        # Each face at i, rotated so that i is first, keeps its winding: (i, b, c).
        expected = sorted(
            tuple(int(x) for x in np.roll(f, -int(np.flatnonzero(f == i)[0]))[1:])
            for f in faces
            if i in f
        )
        row = [tuple(int(x) for x in pair) for pair in fans[i]]
        real = sorted(pair for pair in row if pair != (i, i))
        assert real == expected
        # The padding is the degenerate pair (i, i), and only it.
        assert len(row) - len(real) == fans.shape[1] - len(expected)
    # The unused vertex has padding alone.
    assert np.all(fans[-1] == num - 1)
    with pytest.raises(ValueError, match="vertex_fans"):
        vertex_fans(faces, num - 2)
