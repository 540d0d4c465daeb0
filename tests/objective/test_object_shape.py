"""Object SDF grid and normals from surface samples."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads
from objective_synth import fd_check

from grag_jax.objective import build_object_shape, object_sdf
from grag_jax.objective._contact import object_sdf_world


def _sphere(n=1500, r=0.05):
    # Fibonacci points: evenly spread, like the farthest-point samples of an object SoG
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    a = np.pi * (1 + 5**0.5) * i
    rho = np.sqrt(1 - z * z)
    return r * np.stack([rho * np.cos(a), rho * np.sin(a), z], -1)


def _torus(n=3000, big=0.06, small=0.02, seed=0):
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(0, 2 * np.pi, (2, n))
    return np.stack(
        [
            (big + small * np.cos(b)) * np.cos(a),
            (big + small * np.cos(b)) * np.sin(a),
            small * np.sin(b),
        ],
        -1,
    )


def test_sphere_sdf_and_normals():
    r = 0.05
    pts = _sphere(r=r)
    shape = build_object_shape(pts, grid_size=32, dtype=np.float64)
    q = np.random.default_rng(1).uniform(-0.08, 0.08, size=(400, 3))
    phi = np.asarray(object_sdf(shape, jnp.asarray(q)))
    truth = np.linalg.norm(q, axis=1) - r
    # within a couple of voxels of the truth, and the sign is right away from the surface
    voxel = float(shape.voxel)
    np.testing.assert_allclose(phi, truth, atol=2.5 * voxel)
    far = np.abs(truth) > 2 * voxel
    assert np.all(np.sign(phi[far]) == np.sign(truth[far]))
    n = np.asarray(shape.normals)
    assert np.mean(np.sum(n * pts / r, axis=1)) > 0.98


def test_concave_torus_sign():
    shape = build_object_shape(_torus(), grid_size=40, dtype=np.float64)
    centre_hole = float(object_sdf(shape, jnp.zeros(3)))
    in_tube = float(object_sdf(shape, jnp.array([0.06, 0.0, 0.0])))
    assert centre_hole > 0.03  # the hole is outside, ~big - small away
    assert in_tube < -0.01
    n = np.asarray(shape.normals)
    p = _torus()
    ring = (
        np.stack(
            [
                np.cos(np.arctan2(p[:, 1], p[:, 0])),
                np.sin(np.arctan2(p[:, 1], p[:, 0])),
                np.zeros(len(p)),
            ],
            -1,
        )
        * 0.06
    )
    outward = (p - ring) / np.linalg.norm(p - ring, axis=1, keepdims=True)
    assert np.mean(np.sum(n * outward, axis=1) > 0.5) > 0.97


def test_sdf_outside_grid_and_gradients():
    shape = build_object_shape(_sphere(), grid_size=24, dtype=np.float64)
    far = jnp.array([1.0, 0.0, 0.0])
    assert float(object_sdf(shape, far)) == pytest.approx(0.95, abs=0.01)
    pts = jnp.array([[0.01, 0.02, 0.03], [0.3, -0.2, 0.1], [0.0, 0.0, 0.0]])
    check_grads(jax.jit(lambda p: object_sdf(shape, p)), (pts + 1e-3,), order=1, eps=1e-6)
    g = jax.grad(lambda p: object_sdf(shape, p).sum())(pts)
    assert np.all(np.isfinite(np.asarray(g)))


def test_world_sdf_is_posed_and_scaled():
    shape = build_object_shape(_sphere(r=0.05), grid_size=32, dtype=np.float64)
    rot = jnp.asarray(np.eye(3))
    t = jnp.array([0.1, 0.2, 0.3])
    phi = object_sdf_world(shape, rot, t, 2.0, t[None] + jnp.array([[0.2, 0.0, 0.0]]))
    assert float(phi[0]) == pytest.approx(0.1, abs=0.01)
    x = {"t": t, "s": jnp.array(1.5)}
    fd_check(
        lambda v: object_sdf_world(
            shape, rot, v["t"], v["s"], jnp.array([[0.13, 0.19, 0.33]])
        ).sum(),
        x,
    )


def test_bad_input():
    with pytest.raises(ValueError, match="means"):
        build_object_shape(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        build_object_shape(np.full((10, 3), np.nan))
