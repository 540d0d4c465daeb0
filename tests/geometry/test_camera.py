"""Pinhole projection and rigid transforms: conventions, round trips, masking, gradients."""

import jax
import jax.numpy as jnp
import numpy as np
from jax.test_util import check_grads

from grag_jax import geometry as geo

K = geo.make_intrinsics(500.0, 510.0, 320.0, 240.0)


def test_opencv_convention():
    # A point straight ahead lands on the principal point; +x right, +y down.
    uv, z, valid = geo.project_camera_points(K, jnp.array([[0.0, 0.0, 2.0], [0.2, 0.1, 1.0]]))
    np.testing.assert_allclose(uv[0], [320.0, 240.0])
    np.testing.assert_allclose(uv[1], [320.0 + 100.0, 240.0 + 51.0])
    assert bool(valid.all())
    np.testing.assert_allclose(z, [2.0, 1.0])


def test_backproject_inverts_project_with_extrinsics():
    rng = np.random.default_rng(0)
    rot = geo.so3_exp(rng.normal(size=3) * 0.3)
    trans = jnp.array([0.1, -0.2, 1.5])
    pts = rng.normal(size=(20, 3)) * 0.2
    uv, z, valid = geo.project_points(K, rot, trans, pts)
    assert bool(valid.all())
    cam = geo.backproject(K, uv, z)
    r_cw, t_cw = geo.invert_rigid(rot, trans)
    np.testing.assert_allclose(geo.transform_points(r_cw, t_cw, cam), pts, atol=1e-12)


def test_points_behind_camera_are_masked_and_finite():
    pts = jnp.array([[0.1, 0.1, -1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    uv, _, valid = geo.project_camera_points(K, pts)
    assert valid.tolist() == [False, False, True]
    assert bool(jnp.isfinite(uv).all())
    grad = jax.grad(lambda p: jnp.sum(geo.project_camera_points(K, p)[0]))(pts)
    assert bool(jnp.isfinite(grad).all())


def test_projection_gradients_match_finite_differences():
    rng = np.random.default_rng(1)
    rot = geo.so3_exp(rng.normal(size=3) * 0.3)
    trans = jnp.array([0.1, -0.2, 1.5])
    pts = rng.normal(size=(5, 3)) * 0.2

    def fn(omega, t, x):
        return geo.project_points(K, geo.so3_exp(omega) @ rot, t, x)[0]

    check_grads(
        jax.jit(fn),
        (jnp.zeros(3) + 0.1, trans, pts),
        order=1,
        modes=("fwd", "rev"),
        atol=1e-5,
        rtol=1e-5,
    )
    direction = rng.normal(size=3)
    eps = 1e-6
    fd = (fn(0.1 + eps * direction, trans, pts) - fn(0.1 - eps * direction, trans, pts)) / (2 * eps)
    _, jvp = jax.jvp(lambda w: fn(w, trans, pts), (jnp.full(3, 0.1),), (jnp.asarray(direction),))
    np.testing.assert_allclose(jvp, fd, rtol=1e-6, atol=1e-6)


def test_compose_and_invert():
    rng = np.random.default_rng(2)
    r1, r2 = geo.so3_exp(rng.normal(size=(2, 3)))
    t1, t2 = rng.normal(size=(2, 3))
    pts = rng.normal(size=(7, 3))
    r12, t12 = geo.compose_rigid(r1, t1, r2, t2)
    np.testing.assert_allclose(
        geo.transform_points(r12, t12, pts),
        geo.transform_points(r1, t1, geo.transform_points(r2, t2, pts)),
        atol=1e-12,
    )
    ri, ti = geo.invert_rigid(r12, t12)
    np.testing.assert_allclose(
        geo.transform_points(ri, ti, geo.transform_points(r12, t12, pts)), pts, atol=1e-12
    )
    hom = geo.to_homogeneous(r12, t12)
    np.testing.assert_allclose(hom[:3, :3], r12)
    np.testing.assert_allclose(hom[3], [0, 0, 0, 1])


def test_batched_per_frame_cameras_vmap_matches_loop():
    rng = np.random.default_rng(3)
    rots = geo.so3_exp(rng.normal(size=(4, 3)) * 0.2)
    trans = jnp.asarray(rng.normal(size=(4, 3)) * 0.1 + np.array([0, 0, 2.0]))
    ks = jnp.stack([K] * 4)
    pts = jnp.asarray(rng.normal(size=(4, 6, 3)) * 0.1)
    batched = geo.project_points(ks, rots, trans, pts)[0]
    looped = np.stack([geo.project_points(K, rots[i], trans[i], pts[i])[0] for i in range(4)])
    np.testing.assert_allclose(batched, looped, atol=1e-12)
    jitted = jax.jit(jax.vmap(geo.project_points))(ks, rots, trans, pts)[0]
    np.testing.assert_allclose(jitted, looped, atol=1e-12)
    assert float(geo.mean_focal(K)) == 505.0


def test_projected_radius_value_gradient_and_behind_the_camera():
    """f_bar r / z; at z = 0 (invalid) finite with a finite gradient; batched = looped."""
    k = jnp.asarray(K)
    z = jnp.array([0.5, 2.0, 0.0])
    valid = z > geo.MIN_DEPTH
    r = jnp.array([0.01, 0.02, 0.03])
    f_bar = 0.5 * (K[0, 0] + K[1, 1])
    out = geo.projected_radius(k, r, z, valid)
    np.testing.assert_allclose(out[:2], f_bar * r[:2] / z[:2], rtol=1e-12)
    assert np.all(np.isfinite(np.asarray(out)))
    g = jax.grad(lambda zz: jnp.sum(geo.projected_radius(k, r, zz, valid)))(z)
    assert np.all(np.isfinite(np.asarray(g))) and float(g[2]) == 0.0
    check_grads(
        jax.jit(lambda rr, zz: geo.projected_radius(k, rr, zz, valid[:2])),
        (r[:2], z[:2]),
        order=1,
        modes=("fwd", "rev"),
    )
    ks = jnp.stack([k, 2 * k])
    batched = jax.jit(geo.projected_radius)(ks, jnp.stack([r, r]), jnp.stack([z, z]), valid)
    for i in range(2):
        np.testing.assert_allclose(batched[i], geo.projected_radius(ks[i], r, z, valid))
