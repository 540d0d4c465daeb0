import jax
import jax.numpy as jnp
import numpy as np
from jax.test_util import check_grads

from grag_jax.objective import isotropic_overlap
from grag_jax.objective._overlap import (
    anisotropic_overlap,
    colour_kernel,
    ewa_footprint,
    self_overlap,
)


def _numeric_overlap(mu_i, cov_i, mu_j, cov_j, half=40.0, n=801):
    g = np.linspace(-half, half, n)
    u, v = np.meshgrid(g, g, indexing="xy")
    pts = np.stack([u, v], -1)

    def gauss(mu, cov):
        d = pts - mu
        inv = np.linalg.inv(cov)
        return np.exp(-0.5 * np.einsum("...i,ij,...j->...", d, inv, d))

    cell = (g[1] - g[0]) ** 2
    return float(np.sum(gauss(mu_i, cov_i) * gauss(mu_j, cov_j)) * cell)


def test_isotropic_overlap_equals_numerical_integration():
    mu_i, mu_j = np.array([1.0, -2.0]), np.array([3.5, 0.5])
    for si, sj in ((2.0, 3.0), (1.0, 4.5), (5.0, 0.7)):
        exact = float(isotropic_overlap(mu_i, si**2, mu_j, sj**2))
        numeric = _numeric_overlap(mu_i, si**2 * np.eye(2), mu_j, sj**2 * np.eye(2))
        np.testing.assert_allclose(exact, numeric, rtol=1e-6)


def test_self_overlap_is_pi_sigma_squared():
    np.testing.assert_allclose(
        float(isotropic_overlap(jnp.zeros(2), 9.0, jnp.zeros(2), 9.0)), float(self_overlap(9.0))
    )
    np.testing.assert_allclose(float(self_overlap(4.0)), np.pi * 4.0)


def test_anisotropic_overlap_equals_numerical_integration_and_reduces_to_isotropic():
    mu_i, mu_j = np.array([0.5, 1.0]), np.array([-1.0, 2.5])
    cov = np.array([[6.0, 2.0], [2.0, 3.0]])
    exact = float(anisotropic_overlap(mu_i, 4.0, mu_j, jnp.array([6.0, 2.0, 3.0])))
    np.testing.assert_allclose(exact, _numeric_overlap(mu_i, 4.0 * np.eye(2), mu_j, cov), rtol=1e-6)
    iso = float(isotropic_overlap(mu_i, 4.0, mu_j, 7.0))
    aniso = float(anisotropic_overlap(mu_i, 4.0, mu_j, jnp.array([7.0, 0.0, 7.0])))
    np.testing.assert_allclose(aniso, iso, rtol=1e-12)


def test_overlap_gradients():
    args = (jnp.array([1.0, 2.0]), jnp.array(3.0), jnp.array([2.0, 0.5]), jnp.array(5.0))
    check_grads(jax.jit(isotropic_overlap), args, order=2, modes=["rev", "fwd"])
    args = (
        jnp.array([1.0, 2.0]),
        jnp.array(3.0),
        jnp.array([2.0, 0.5]),
        jnp.array([5.0, 1.0, 4.0]),
    )
    check_grads(jax.jit(anisotropic_overlap), args, order=2, modes=["rev", "fwd"])
    check_grads(
        lambda a, b: colour_kernel(a, b, 0.15),
        (jnp.array([0.2, 0.4, 0.5]), jnp.array([0.25, 0.3, 0.55])),
        order=2,
        eps=1e-6,
    )


def test_colour_kernel_values():
    c = jnp.array([0.2, 0.3, 0.4])
    assert float(colour_kernel(c, c, 0.15)) == 1.0
    d = jnp.array([0.35, 0.3, 0.4])
    np.testing.assert_allclose(float(colour_kernel(c, d, 0.15)), np.exp(-1.0), rtol=1e-12)


def test_ewa_footprint_on_axis_matches_isotropic_and_grows_off_axis():
    std, z, f = 0.01, 0.5, 600.0
    on_axis = ewa_footprint(jnp.array([0.0, 0.0, z]), f, f, std, z)
    np.testing.assert_allclose(
        np.asarray(on_axis), [(f * std / z) ** 2, 0.0, (f * std / z) ** 2], rtol=1e-12
    )
    off = np.asarray(ewa_footprint(jnp.array([0.2, 0.1, z]), f, f, std, z))
    assert off[0] > on_axis[0] and off[1] > 0
    assert off[0] * off[2] - off[1] ** 2 > 0  # positive definite
    check_grads(
        jax.jit(lambda p: ewa_footprint(p, f, f, std, p[2])), (jnp.array([0.2, 0.1, z]),), order=1
    )


def test_overlaps_vectorise():
    mu = jax.random.normal(jax.random.PRNGKey(0), (5, 7, 2))
    out = isotropic_overlap(mu, jnp.ones((5, 7)), jnp.zeros((5, 7, 2)), 2 * jnp.ones((5, 7)))
    assert out.shape == (5, 7)
