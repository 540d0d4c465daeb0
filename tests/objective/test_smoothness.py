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
