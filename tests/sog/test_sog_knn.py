"""kNN association of projected object Gaussians with image Gaussians, and SoG projection."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from grag_jax.geometry import make_intrinsics, so3_exp
from grag_jax.sog import ObjectSoG, knn_image_gaussians, project_object_sog


def _brute(q, mu, valid, k):
    d2 = ((q[:, None] - mu[None]) ** 2).sum(-1)
    d2[:, ~valid] = np.inf
    return np.sort(d2, axis=1)[:, :k]


def test_matches_brute_force_and_skips_invalid():
    rng = np.random.default_rng(0)
    q = rng.uniform(0, 100, (40, 2))
    mu = rng.uniform(0, 100, (200, 2))
    valid = rng.uniform(size=200) < 0.7
    idx, ok = knn_image_gaussians(q, mu, valid, k=16)
    idx, ok = np.asarray(idx), np.asarray(ok)
    assert idx.shape == (40, 16) and idx.dtype == np.int32 and ok.all()
    assert valid[idx].all()
    d2 = ((q[:, None] - mu[idx]) ** 2).sum(-1)
    np.testing.assert_allclose(d2, _brute(q, mu, valid, 16), rtol=1e-12)
    assert np.all(np.diff(d2, axis=1) >= 0)  # nearest first


@pytest.mark.parametrize("m, n_valid, k", [(100, 10, 64), (10, 10, 64), (10, 3, 4), (50, 0, 8)])
def test_fewer_valid_than_k(m, n_valid, k):
    rng = np.random.default_rng(1)
    q = rng.uniform(0, 50, (7, 2))
    mu = rng.uniform(0, 50, (m, 2))
    valid = np.zeros(m, bool)
    valid[rng.choice(m, n_valid, replace=False)] = True
    idx, ok = map(np.asarray, knn_image_gaussians(q, mu, valid, k=k))
    assert idx.shape == (7, k)
    assert np.all(ok.sum(1) == min(n_valid, k))
    assert np.all(ok[:, : min(n_valid, k)])  # valid slots come first
    assert np.all((idx >= 0) & (idx < m))
    assert np.all(idx[~ok] == 0)
    if n_valid:
        assert valid[idx[ok]].all()
        assert set(idx[0][ok[0]].tolist()) == set(np.flatnonzero(valid).tolist()) or n_valid > k


def test_invalid_queries():
    rng = np.random.default_rng(2)
    q = rng.uniform(0, 50, (5, 2))
    q[1] = np.nan
    q[3, 0] = np.inf
    mu = rng.uniform(0, 50, (20, 2))
    qv = np.array([True, True, True, True, False])
    idx, ok = knn_image_gaussians(q, mu, np.ones(20, bool), k=4, query_valid=qv)
    ok = np.asarray(ok)
    assert ok[[0, 2]].all() and not ok[[1, 3, 4]].any()
    assert np.all(np.asarray(idx)[~ok] == 0)


def test_jit_and_vmap():
    rng = np.random.default_rng(3)
    q = jnp.asarray(rng.uniform(0, 64, (3, 30, 2)))
    mu = jnp.asarray(rng.uniform(0, 64, (3, 50, 2)))
    valid = jnp.asarray(rng.uniform(size=(3, 50)) < 0.5)
    f = jax.jit(knn_image_gaussians, static_argnames="k")
    batched = jax.vmap(lambda a, b, c: knn_image_gaussians(a, b, c, k=8))(q, mu, valid)
    for t in range(3):
        eager = knn_image_gaussians(q[t], mu[t], valid[t], k=8)
        jitted = f(q[t], mu[t], valid[t], k=8)
        for a, b, c in zip(eager, jitted, (batched[0][t], batched[1][t]), strict=True):
            np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(a, c)


def test_gradient_does_not_flow_through_selection():
    rng = np.random.default_rng(4)
    q0 = jnp.asarray(rng.uniform(0, 30, (12, 2)))
    mu0 = jnp.asarray(rng.uniform(0, 30, (40, 2)))
    valid = jnp.asarray(np.arange(40) < 33)

    def energy(q, mu):
        idx, ok = knn_image_gaussians(q, mu, valid, k=5)
        d2 = jnp.sum((q[:, None, :] - mu[idx]) ** 2, axis=-1)
        return jnp.sum(jnp.where(ok, jnp.exp(-d2 / 50.0), 0.0))

    gq, gmu = jax.jit(jax.grad(energy, argnums=(0, 1)))(q0, mu0)
    assert np.all(np.isfinite(gq)) and np.all(np.isfinite(gmu))
    # With the selection held fixed the gradient is the analytic one.
    idx, ok = knn_image_gaussians(q0, mu0, valid, k=5)
    diff = q0[:, None, :] - mu0[idx]
    w = jnp.where(ok, jnp.exp(-jnp.sum(diff**2, -1) / 50.0), 0.0)
    np.testing.assert_allclose(gq, jnp.sum(w[..., None] * (-2.0 / 50.0) * diff, 1), rtol=1e-10)
    assert np.all(np.asarray(gmu)[33:] == 0)  # invalid image Gaussians never receive gradient
    # Random points have no distance ties, so the selection is locally constant: FD agrees.
    check_grads(jax.jit(energy), (q0, mu0), order=1, modes=("rev",), eps=1e-4)


def test_gradient_finite_with_invalid_and_degenerate():
    q = jnp.zeros((3, 2))  # all queries coincide with one image Gaussian: zero distances
    mu = jnp.zeros((4, 2))
    valid = jnp.array([True, False, False, False])

    def energy(q):
        idx, ok = knn_image_gaussians(q, mu, valid, k=3)
        d = jnp.linalg.norm(q[:, None, :] - mu[idx] + 1e-3, axis=-1)
        return jnp.sum(jnp.where(ok, d, 0.0))

    assert np.all(np.isfinite(jax.grad(energy)(q)))


def _object_sog():
    rng = np.random.default_rng(5)
    return ObjectSoG(
        means=jnp.asarray(rng.normal(0, 0.05, (20, 3))),
        radii=jnp.asarray(rng.uniform(0.002, 0.01, 20)),
        colors=jnp.asarray(rng.uniform(size=(20, 3))),
    )


def test_project_object_sog_formula():
    sog = _object_sog()
    K = make_intrinsics(500.0, 520.0, 320.0, 240.0)
    R_wc = so3_exp(jnp.array([0.1, -0.2, 0.05]))
    t_wc = jnp.array([0.01, 0.02, 0.6])
    R = so3_exp(jnp.array([0.3, 0.2, -0.1]))
    t = jnp.array([0.0, 0.01, 0.02])
    s = 1.3
    uv, sigma, z, valid = project_object_sog(sog, K, R_wc, t_wc, R, t, s)
    x_cam = (s * sog.means @ R.T + t) @ R_wc.T + t_wc
    np.testing.assert_allclose(z, x_cam[:, 2], rtol=1e-12)
    np.testing.assert_allclose(uv[:, 0], 500 * x_cam[:, 0] / x_cam[:, 2] + 320, rtol=1e-12)
    np.testing.assert_allclose(uv[:, 1], 520 * x_cam[:, 1] / x_cam[:, 2] + 240, rtol=1e-12)
    np.testing.assert_allclose(sigma, 510 * s * sog.radii / x_cam[:, 2], rtol=1e-12)
    assert valid.all()

    def f(t, s):
        uv, sigma, _, _ = project_object_sog(sog, K, R_wc, t_wc, R, t, s)
        return jnp.sum(jnp.sin(uv / 50.0)) + jnp.sum(sigma)

    check_grads(jax.jit(f), (t, s), order=1, modes=("rev",))


def test_project_behind_camera_is_finite():
    sog = _object_sog()
    K = make_intrinsics(500.0, 500.0, 320.0, 240.0)
    eye = jnp.eye(3)
    t = jnp.array([0.0, 0.0, -0.5])  # the whole object behind the camera, one point at z = 0
    sog = ObjectSoG(means=sog.means.at[0].set(jnp.array([0.0, 0.0, 0.5])), radii=sog.radii,
                    colors=sog.colors)  # fmt: skip
    uv, sigma, z, valid = project_object_sog(sog, K, eye, jnp.zeros(3), eye, t, 1.0)
    assert not np.asarray(valid).any()
    assert np.all(np.isfinite(uv)) and np.all(np.isfinite(sigma))
    g = jax.grad(lambda t: jnp.sum(project_object_sog(sog, K, eye, jnp.zeros(3), eye, t)[1]))(t)
    assert np.all(np.isfinite(g))
