"""SO(3) maps: round trips, singular points (zero angle, pi), gradients vs finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from grag_jax import geometry as geo


def _random_axis_angles(rng, n, max_angle=np.pi - 1e-3):
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return axis * rng.uniform(0.0, max_angle, size=(n, 1))


def _central_difference(fn, x, direction, eps=1e-6):
    return (fn(x + eps * direction) - fn(x - eps * direction)) / (2 * eps)


def test_exp_is_orthonormal_and_matches_scipy():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    omega = _random_axis_angles(rng, 64)
    rot = np.asarray(geo.so3_exp(omega))
    np.testing.assert_allclose(
        rot @ np.swapaxes(rot, -1, -2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-12)
    np.testing.assert_allclose(rot, Rotation.from_rotvec(omega).as_matrix(), atol=1e-12)


def test_log_inverts_exp_including_small_angles():
    rng = np.random.default_rng(1)
    omega = np.concatenate([_random_axis_angles(rng, 32), 1e-9 * rng.normal(size=(4, 3))])
    np.testing.assert_allclose(geo.so3_log(geo.so3_exp(omega)), omega, atol=1e-10)


def test_log_at_pi_returns_angle_pi():
    for axis in np.eye(3):
        omega = np.pi * axis
        back = np.asarray(geo.so3_log(geo.so3_exp(omega)))
        assert np.isclose(np.linalg.norm(back), np.pi, atol=1e-7)
        # +-axis are both valid logarithms at pi.
        assert np.allclose(np.abs(back), np.abs(omega), atol=1e-6)


def test_quaternion_round_trips_and_product():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(2)
    omega = _random_axis_angles(rng, 32)
    quat = geo.axis_angle_to_quat(omega)
    np.testing.assert_allclose(geo.quat_to_matrix(quat), geo.so3_exp(omega), atol=1e-12)
    np.testing.assert_allclose(geo.quat_to_axis_angle(quat), omega, atol=1e-10)
    rot = Rotation.from_rotvec(omega)
    xyzw = rot.as_quat()
    expected_wxyz = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
    expected_wxyz *= np.sign(expected_wxyz[:, :1])
    np.testing.assert_allclose(geo.matrix_to_quat(rot.as_matrix()), expected_wxyz, atol=1e-10)
    q1, q2 = quat[:16], quat[16:]
    np.testing.assert_allclose(
        geo.quat_to_matrix(geo.quat_multiply(q1, q2)),
        geo.quat_to_matrix(q1) @ geo.quat_to_matrix(q2),
        atol=1e-12,
    )
    np.testing.assert_allclose(
        geo.quat_multiply(q1, geo.quat_conjugate(q1)),
        np.broadcast_to([1.0, 0, 0, 0], q1.shape),
        atol=1e-12,
    )


def test_matrix_to_quat_every_branch():
    # Rotations by ~pi about each axis select each of Shepperd's four cases.
    for omega in [np.zeros(3), np.array([3.1, 0, 0]), np.array([0, 3.1, 0]), np.array([0, 0, 3.1])]:
        rot = geo.so3_exp(omega)
        np.testing.assert_allclose(geo.quat_to_matrix(geo.matrix_to_quat(rot)), rot, atol=1e-12)


def test_rotation_6d_round_trip():
    rng = np.random.default_rng(3)
    rot = geo.so3_exp(_random_axis_angles(rng, 16))
    np.testing.assert_allclose(
        geo.rotation_6d_to_matrix(geo.matrix_to_rotation_6d(rot)), rot, atol=1e-12
    )


@pytest.mark.parametrize(
    "fn",
    [
        lambda w: geo.so3_exp(w),
        lambda w: geo.axis_angle_to_quat(w),
        lambda w: geo.so3_log(geo.so3_exp(w) @ geo.so3_exp(jnp.array([0.3, -0.2, 0.5]))),
        lambda w: geo.quat_to_axis_angle(geo.axis_angle_to_quat(w)),
        lambda w: geo.rotation_6d_to_matrix(
            jnp.concatenate([w + jnp.array([1.0, 0, 0]), jnp.array([0.1, 1.0, 0.2])])
        ),
    ],
)
def test_gradients_match_finite_differences(fn):
    rng = np.random.default_rng(4)
    for _ in range(3):
        w = rng.normal(size=3) * 0.7
        check_grads(jax.jit(fn), (w,), order=1, modes=("fwd", "rev"), atol=1e-6, rtol=1e-6)
        direction = rng.normal(size=3)
        _, jvp = jax.jvp(fn, (w,), (direction,))
        np.testing.assert_allclose(jvp, _central_difference(fn, w, direction), atol=1e-6)


@pytest.mark.parametrize(
    "fn",
    [
        lambda w: geo.so3_exp(w).sum(),
        lambda w: geo.axis_angle_to_quat(w).sum(),
        lambda w: geo.so3_log(geo.so3_exp(w)).sum(),
        lambda w: geo.quat_to_axis_angle(geo.axis_angle_to_quat(w)).sum(),
        lambda w: geo.rotation_angle_between(geo.so3_exp(w), jnp.eye(3)),
    ],
)
def test_gradient_finite_at_zero_angle(fn):
    grad = jax.grad(fn)(jnp.zeros(3))
    assert np.all(np.isfinite(grad))
    # Second order too: optimisers with curvature (LM, BFGS) differentiate twice.
    hess = jax.hessian(fn)(jnp.zeros(3))
    assert np.all(np.isfinite(hess))


def test_exp_derivative_at_zero_is_skew():
    jac = jax.jacfwd(geo.so3_exp)(jnp.zeros(3))
    for i in range(3):
        np.testing.assert_allclose(jac[..., i], geo.skew(jnp.eye(3)[i]), atol=1e-12)


def test_log_gradient_finite_at_pi():
    grad = jax.grad(lambda w: geo.so3_log(geo.so3_exp(w)).sum())(jnp.array([0.0, 0.0, np.pi]))
    assert np.all(np.isfinite(grad))


def test_jit_and_vmap_agree_with_eager():
    rng = np.random.default_rng(5)
    omega = _random_axis_angles(rng, 8)
    eager = geo.so3_log(geo.so3_exp(omega))
    jitted = jax.jit(lambda w: geo.so3_log(geo.so3_exp(w)))(omega)
    looped = np.stack([geo.so3_log(geo.so3_exp(w)) for w in omega])
    np.testing.assert_allclose(jitted, eager, atol=1e-12)
    np.testing.assert_allclose(
        jax.vmap(lambda w: geo.so3_log(geo.so3_exp(w)))(omega), looped, atol=1e-12
    )


def test_float32_is_preserved():
    out = geo.so3_exp(jnp.zeros(3, dtype=jnp.float32))
    assert out.dtype == jnp.float32
