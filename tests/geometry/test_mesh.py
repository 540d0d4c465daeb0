"""Vertex normals: direction on a known mesh, host and JAX agree, gradients, singular points."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh
from jax.test_util import check_grads

from grag_jax.geometry import mean_edge_length, vertex_normals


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
