import jax
import jax.numpy as jnp
import numpy as np
from jax.test_util import check_grads
from objective_synth import fd_check

from grag_jax.geometry import so3_exp
from grag_jax.objective._smoothness import smoothness_loss


def test_zero_for_constant_velocity_and_constant_angular_velocity():
    t = jnp.arange(6.0)[:, None] * jnp.array([0.01, -0.02, 0.005])
    rot = so3_exp(jnp.arange(6.0)[:, None] * jnp.array([0.0, 0.05, 0.02]))
    valid = jnp.ones(6, bool)
    assert abs(float(smoothness_loss(t, 2 * t, rot, valid, 1.0))) < 1e-12


def test_value_of_a_jump_and_masking_of_invalid_frames():
    t = jnp.zeros((5, 3)).at[2, 0].set(1.0)
    rot = jnp.broadcast_to(jnp.eye(3), (5, 3, 3))
    valid = jnp.ones(5, bool)
    # D2 at t=1..3: 1, -2, 1 -> 1 + 4 + 1 = 6 for one translation
    assert float(smoothness_loss(t, jnp.zeros((5, 3)), rot, valid, 1.0)) == 6.0
    valid = valid.at[4].set(False)
    assert float(smoothness_loss(t, jnp.zeros((5, 3)), rot, valid, 1.0)) == 5.0
    assert float(smoothness_loss(t[:2], t[:2], rot[:2], valid[:2], 1.0)) == 0.0


def test_rotation_term_and_gradients_including_identical_rotations():
    rng = np.random.default_rng(0)
    x = {
        "th": jnp.asarray(rng.normal(size=(5, 3))) * 0.01,
        "to": jnp.asarray(rng.normal(size=(5, 3))) * 0.01,
        "w": jnp.asarray(rng.normal(size=(5, 3))) * 0.1,
    }
    valid = jnp.ones(5, bool)
    f = lambda v: smoothness_loss(v["th"], v["to"], so3_exp(v["w"]), valid, 0.3)
    fd_check(f, x)
    check_grads(  # jitted: eager derivatives of the SO(3) maps dispatch op by op (slow)
        jax.jit(lambda w: smoothness_loss(x["th"], x["to"], so3_exp(w), valid, 0.3)),
        (x["w"],),
        order=1,
        eps=1e-6,
    )
    # zero rotation everywhere: finite gradient
    zero = jnp.zeros((5, 3))
    g = jax.jit(jax.grad(lambda w: smoothness_loss(zero, zero, so3_exp(w), valid, 1.0)))(zero)
    assert np.all(np.isfinite(np.asarray(g)))
    # a rotation jolt is penalised by lambda_R
    w = jnp.zeros((5, 3)).at[2, 2].set(0.1)
    v1 = float(smoothness_loss(zero, zero, so3_exp(w), valid, 1.0))
    v2 = float(smoothness_loss(zero, zero, so3_exp(w), valid, 2.0))
    assert v1 > 0 and abs(v2 - 2 * v1) < 1e-12


def test_by_frame_is_what_one_frame_changes():
    from grag_jax.objective._smoothness import smoothness_by_frame

    rng = np.random.default_rng(1)
    th, to = (jnp.asarray(rng.normal(size=(7, 3))) * 0.01 for _ in range(2))
    w = jnp.asarray(rng.normal(size=(7, 3))) * 0.1
    valid = jnp.ones(7, bool).at[6].set(False)
    per = smoothness_by_frame(th, to, so3_exp(w), valid, 0.3)
    total = smoothness_loss(th, to, so3_exp(w), valid, 0.3)
    assert per.shape == (7,)
    # Each second difference spans three frames.
    np.testing.assert_allclose(float(jnp.sum(per)), 3.0 * float(total), rtol=1e-12)
    # Turning one frame changes the loss by the change of that frame's entry.
    for t in range(7):
        w2 = w.at[t].add(jnp.array([0.3, -0.2, 0.1]))
        changed = smoothness_loss(th, to, so3_exp(w2), valid, 0.3) - total
        moved = smoothness_by_frame(th, to, so3_exp(w2), valid, 0.3)[t] - per[t]
        np.testing.assert_allclose(float(changed), float(moved), rtol=1e-10, atol=1e-14)
    # Fewer than three frames: zeros; and the gradient (float64 FD check).
    short = smoothness_by_frame(th[:2], to[:2], so3_exp(w[:2]), valid[:2], 1.0)
    assert np.all(np.asarray(short) == 0)
    fd_check(lambda v: jnp.sum(smoothness_by_frame(th, v, so3_exp(w), valid, 0.3) ** 2), to)


def _hand_pose_inputs(seed, frames=6):
    rng = np.random.default_rng(seed)
    pose = jnp.asarray(rng.normal(size=(frames, 45))) * 0.2
    orient = jnp.asarray(rng.normal(size=(frames, 3))) * 0.3
    return pose, orient


def test_hand_pose_smoothness_values_and_masking():
    from grag_jax.objective._smoothness import hand_pose_smoothness

    # Constant articulation velocity and constant angular velocity: no penalty.
    k = jnp.arange(6.0)[:, None]
    pose = k * jnp.linspace(-0.05, 0.05, 45)[None]
    rot = so3_exp(k * jnp.array([0.02, -0.04, 0.01]))
    valid = jnp.ones(6, bool)
    assert abs(float(hand_pose_smoothness(pose, rot, valid, 1.0, 1.0))) < 1e-12
    # One joint angle jolted by 1 at frame 2: D2 = 1, -2, 1 -> 6, times lambda_A.
    jolt = jnp.zeros((5, 45)).at[2, 7].set(1.0)
    still = jnp.broadcast_to(jnp.eye(3), (5, 3, 3))
    assert float(hand_pose_smoothness(jolt, still, jnp.ones(5, bool), 0.5, 9.0)) == 3.0
    # The difference that needs the invalid last frame is dropped: 1 + 4 left.
    masked = jnp.ones(5, bool).at[4].set(False)
    assert float(hand_pose_smoothness(jolt, still, masked, 0.5, 9.0)) == 2.5
    # A turn of the hand weighs with lambda_O, not lambda_A.
    turn = so3_exp(jnp.zeros((5, 3)).at[2, 1].set(0.1))
    zero = jnp.zeros((5, 45))
    v1 = float(hand_pose_smoothness(zero, turn, jnp.ones(5, bool), 7.0, 1.0))
    v2 = float(hand_pose_smoothness(zero, turn, jnp.ones(5, bool), 0.0, 2.0))
    assert v1 > 0 and abs(v2 - 2 * v1) < 1e-12
    assert float(hand_pose_smoothness(jolt[:2], still[:2], valid[:2], 1.0, 1.0)) == 0.0


def test_hand_pose_smoothness_gradients_float64_and_float32():
    from grag_jax.objective._smoothness import hand_pose_smoothness

    pose, orient = _hand_pose_inputs(2)
    valid = jnp.ones(6, bool).at[0].set(False)
    f = lambda v: hand_pose_smoothness(v["p"], so3_exp(v["w"]), valid, 0.003, 0.02)
    fd_check(f, {"p": pose, "w": orient})
    check_grads(jax.jit(f), ({"p": pose, "w": orient},), order=1, eps=1e-6)
    # float32, the dtype users run: the derivative along random directions against central
    # differences of the float64 function at the float32 point.
    p32, w32 = pose.astype(jnp.float32), orient.astype(jnp.float32)
    g32 = jax.jit(jax.grad(f))({"p": p32, "w": w32})
    rng = np.random.default_rng(3)
    for _ in range(3):
        dp, dw = rng.normal(size=pose.shape), rng.normal(size=orient.shape)
        eps = 1e-5
        x64 = {"p": p32.astype(jnp.float64), "w": w32.astype(jnp.float64)}
        up = f({"p": x64["p"] + eps * dp, "w": x64["w"] + eps * dw})
        down = f({"p": x64["p"] - eps * dp, "w": x64["w"] - eps * dw})
        fd = float(up - down) / (2 * eps)
        analytic = float(jnp.sum(g32["p"] * dp) + jnp.sum(g32["w"] * dw))
        np.testing.assert_allclose(analytic, fd, rtol=2e-3, atol=1e-6)
    # Identical rotations in every frame (log at the identity): finite gradient.
    still = jnp.zeros((6, 3))
    g = jax.jit(jax.grad(lambda w: hand_pose_smoothness(pose, so3_exp(w), valid, 1.0, 1.0)))(still)
    assert np.all(np.isfinite(np.asarray(g)))


def test_hand_pose_smoothness_jit_eager_vmap_loop_and_by_frame():
    from grag_jax.objective._smoothness import (
        hand_pose_smoothness,
        hand_pose_smoothness_by_frame,
    )

    pose, orient = _hand_pose_inputs(4, frames=7)
    valid = jnp.ones(7, bool).at[6].set(False)
    f = lambda p, w: hand_pose_smoothness(p, so3_exp(w), valid, 0.003, 0.02)
    np.testing.assert_allclose(float(jax.jit(f)(pose, orient)), float(f(pose, orient)), 1e-12)
    batch_p = jnp.stack([pose, 0.5 * pose, -pose])
    batch_w = jnp.stack([orient, 2 * orient, 0 * orient])
    mapped = jax.vmap(f)(batch_p, batch_w)
    looped = [float(f(p, w)) for p, w in zip(batch_p, batch_w, strict=True)]
    np.testing.assert_allclose(np.asarray(mapped), looped, rtol=1e-12)
    # Per frame: each difference spans three frames, and one frame's change is its entry's.
    per = hand_pose_smoothness_by_frame(pose, so3_exp(orient), valid, 0.003, 0.02)
    total = f(pose, orient)
    np.testing.assert_allclose(float(jnp.sum(per)), 3.0 * float(total), rtol=1e-12)
    for t in range(7):
        p2 = pose.at[t].add(0.1)
        changed = f(p2, orient) - total
        moved = hand_pose_smoothness_by_frame(p2, so3_exp(orient), valid, 0.003, 0.02)[t]
        np.testing.assert_allclose(float(changed), float(moved - per[t]), rtol=1e-10, atol=1e-14)
