"""MANO forward pass: rest pose, locality of joints, jit/vmap, conventions, gradients."""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from grag_jax.hand import (
    JOINT_NAMES_21,
    MANO_PARENTS,
    default_hand,
    full_pose,
    hand_forward,
    mirror_hand,
    mirror_pose,
    rest_joints,
)


@pytest.fixture(scope="module")
def hand():
    return default_hand()


def _params(seed: int, frames: tuple[int, ...] = (), angle: float = 0.4):
    rng = np.random.default_rng(seed)
    return (
        jnp.asarray(rng.normal(size=frames + (10,))),
        jnp.asarray(rng.normal(scale=angle, size=frames + (45,))),
        jnp.asarray(rng.normal(scale=1.0, size=frames + (3,))),
        jnp.asarray(rng.normal(scale=0.1, size=frames + (3,))),
    )


def test_zero_pose_returns_template(hand):
    out = hand_forward(hand, jnp.zeros(10), jnp.zeros(45), jnp.zeros(3), jnp.zeros(3))
    np.testing.assert_allclose(out.vertices, hand.v_template, atol=1e-12)
    joints16 = rest_joints(hand)
    assert out.joints.shape == (21, 3) and len(JOINT_NAMES_21) == 21
    np.testing.assert_allclose(out.joints[0], joints16[0], atol=1e-12)
    np.testing.assert_allclose(out.joints[1:4], joints16[13:16], atol=1e-12)
    np.testing.assert_allclose(out.joints[4], hand.v_template[hand.fingertip_ids[0]], atol=1e-12)
    np.testing.assert_allclose(out.joints[17:20], joints16[7:10], atol=1e-12)


def _subtree(j: int) -> set[int]:
    out = {j}
    for k, p in enumerate(MANO_PARENTS):
        if p in out:
            out.add(k)
    return out


@pytest.mark.parametrize("joint", [2, 5, 13, 9])
def test_one_joint_moves_only_its_vertices(hand, joint):
    pose = np.zeros(45)
    pose[3 * (joint - 1) : 3 * joint] = [0.3, -0.5, 0.8]
    out = hand_forward(hand, jnp.zeros(10), jnp.asarray(pose), jnp.zeros(3), jnp.zeros(3))
    moved = np.linalg.norm(np.asarray(out.vertices - hand.v_template), axis=1) > 1e-9
    influence = np.asarray(hand.weights)[:, sorted(_subtree(joint))].sum(1) > 0
    assert moved.any()
    assert not (moved & ~influence).any(), "a vertex without influence from the joint moved"
    assert (influence & ~moved).sum() <= 0.02 * influence.sum()


def test_jit_matches_eager_and_vmap_matches_loop(hand):
    betas, pose, go, tr = _params(0, frames=(4,))
    fn = lambda b, p, g, t, s: hand_forward(hand, b, p, g, t, s)
    scale = jnp.array([1.0, 0.9, 1.1, 1.02])
    batched = fn(betas, pose, go, tr, scale)
    jitted = jax.jit(fn)(betas, pose, go, tr, scale)
    np.testing.assert_allclose(batched.vertices, jitted.vertices, atol=1e-12)
    for t in range(4):
        single = fn(betas[t], pose[t], go[t], tr[t], scale[t])
        np.testing.assert_allclose(batched.vertices[t], single.vertices, atol=1e-12)
        np.testing.assert_allclose(batched.joints[t], single.joints, atol=1e-12)


def test_scale_and_translation_semantics(hand):
    betas, pose, go, tr = _params(1)
    base = hand_forward(hand, betas, pose, go, jnp.zeros(3))
    out = hand_forward(hand, betas, pose, go, tr, 1.07)
    np.testing.assert_allclose(out.vertices, 1.07 * base.vertices + tr, atol=1e-12)
    # The global rotation turns the hand about its rest wrist joint.
    rot = hand_forward(hand, betas, jnp.zeros(45), go, jnp.zeros(3))
    np.testing.assert_allclose(rot.joints[0], rest_joints(hand, betas)[0], atol=1e-12)


def test_pca_and_mean_conventions(hand):
    q, _ = np.linalg.qr(np.random.default_rng(2).normal(size=(45, 45)))
    mean = np.random.default_rng(3).normal(scale=0.1, size=45)
    model = eqx.tree_at(
        lambda m: (m.hands_components, m.hands_mean), hand, (jnp.asarray(q), jnp.asarray(mean))
    )
    coeffs = jnp.asarray(np.random.default_rng(4).normal(scale=0.3, size=12))
    theta = q[:12].T @ np.asarray(coeffs)
    np.testing.assert_allclose(full_pose(model, coeffs, pca=True), theta, atol=1e-12)
    np.testing.assert_allclose(
        full_pose(model, coeffs, pca=True, add_mean=True), theta + mean, atol=1e-12
    )
    a = hand_forward(model, jnp.zeros(10), coeffs, jnp.zeros(3), jnp.zeros(3), pca=True)
    b = hand_forward(model, jnp.zeros(10), jnp.asarray(theta), jnp.zeros(3), jnp.zeros(3))
    np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-12)
    with pytest.raises(ValueError, match="45 axis-angle"):
        hand_forward(model, jnp.zeros(10), coeffs, jnp.zeros(3), jnp.zeros(3))


def test_left_hand_is_the_mirror_image(hand):
    left = default_hand("left")
    assert left.side == "left" and mirror_hand(hand).side == "left"
    betas, pose, go, tr = _params(5)
    m = jnp.array([-1.0, 1.0, 1.0])
    right_out = hand_forward(hand, betas, pose, go, tr)
    left_out = hand_forward(left, betas, mirror_pose(pose), mirror_pose(go), tr * m)
    np.testing.assert_allclose(left_out.vertices, right_out.vertices * m, atol=1e-12)
    np.testing.assert_allclose(left_out.joints, right_out.joints * m, atol=1e-12)


def test_forward_kinematics_gradients_match_finite_differences(hand):
    betas, pose, go, tr = _params(6)

    @jax.jit
    def f_model(model, b, p, g, t, s):  # the model as an argument compiles faster
        out = hand_forward(model, b, p, g, t, s)
        return jnp.concatenate([out.joints.reshape(-1), out.vertices[::37].reshape(-1)])

    f = functools.partial(f_model, hand)

    args = (betas, pose, go, tr, jnp.asarray(1.03))
    check_grads(f, args, order=1, modes=("rev",), atol=1e-6, rtol=1e-5)
    rng = np.random.default_rng(7)
    dirs = [jnp.asarray(rng.normal(size=np.shape(a))) for a in args]
    eps = 1e-6
    plus = f(*[a + eps * d for a, d in zip(args, dirs, strict=True)])
    minus = f(*[a - eps * d for a, d in zip(args, dirs, strict=True)])
    fd = (plus - minus) / (2 * eps)
    _, jvp = jax.jvp(f, args, tuple(dirs))
    np.testing.assert_allclose(jvp, fd, atol=1e-7, rtol=1e-6)


def test_gradient_finite_at_zero_pose(hand):
    g = jax.jit(
        jax.grad(lambda p: jnp.sum(hand_forward(hand, jnp.zeros(10), p, p[:3], p[3:6]).joints))
    )(jnp.zeros(45))
    assert np.all(np.isfinite(g))
