"""Capsule SDF of the hand: sign, accuracy near the surface, gradients, batching."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from grag_jax.geometry import vertex_normals
from grag_jax.hand import Capsules, default_hand, hand_capsules, hand_forward, hand_sdf


@pytest.fixture(scope="module")
def hand():
    return default_hand()


def _pose(seed):
    rng = np.random.default_rng(seed)
    return jnp.asarray(rng.normal(scale=0.3, size=45)), jnp.asarray(rng.normal(size=3))


def test_sign_and_surface_accuracy(hand):
    # A mild pose: large random ones make fingers interpenetrate, where "outside one finger"
    # is legitimately inside another.
    pose, go = _pose(0)
    pose = 0.5 * pose
    out = hand_forward(hand, jnp.zeros(10), pose, go, jnp.zeros(3))
    caps = hand_capsules(hand, out)
    v = np.asarray(out.vertices)
    n = vertex_normals(v, hand.faces)
    outside = hand_sdf(caps, jnp.asarray(v + 0.006 * n))
    inside = hand_sdf(caps, jnp.asarray(v - 0.004 * n))
    surface = hand_sdf(caps, jnp.asarray(v))
    # Capsules round off the flat palm's edges, so a few outside points there read inside.
    assert np.mean(np.asarray(outside) > 0) > 0.9
    assert np.mean(np.asarray(inside) < 0) > 0.9
    assert np.median(np.abs(np.asarray(surface))) < 0.0025
    assert float(hand_sdf(caps, out.joints[9])) < -0.005  # the middle knuckle is inside
    assert float(hand_sdf(caps, out.joints[0] + jnp.array([0.0, 0.3, 0.0]))) > 0.2


def test_gradients_match_finite_differences(hand):
    pose, go = _pose(1)
    rng = np.random.default_rng(2)
    out0 = hand_forward(hand, jnp.zeros(10), pose, go, jnp.zeros(3))
    pts = out0.vertices[::50] + jnp.asarray(rng.normal(scale=0.01, size=(16, 3)))

    @jax.jit
    def f_model(model, p, g, x, b):  # the model as an argument compiles faster
        out = hand_forward(model, b, p, g, jnp.zeros(3))
        return hand_sdf(hand_capsules(model, out), x, smoothness=2e-3)

    f = functools.partial(f_model, hand)

    args = (pose, go, pts, jnp.asarray(rng.normal(size=10)))
    check_grads(f, args, order=1, modes=("rev",), atol=1e-6, rtol=1e-4)
    dirs = tuple(jnp.asarray(rng.normal(size=np.shape(a))) for a in args)
    eps = 1e-6
    fd = (f(*[a + eps * d for a, d in zip(args, dirs, strict=True)]) - f(
        *[a - eps * d for a, d in zip(args, dirs, strict=True)]
    )) / (2 * eps)  # fmt: skip
    _, jvp = jax.jvp(f, args, dirs)
    np.testing.assert_allclose(jvp, fd, atol=1e-6, rtol=1e-4)


def test_finite_for_degenerate_capsules_and_points_on_the_axis():
    caps = Capsules(
        start=jnp.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]),
        end=jnp.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]]),  # the first has zero length
        radius=jnp.array([0.01, 0.02]),
    )
    pts = jnp.array([[0.0, 0.0, 0.0], [0.15, 0.0, 0.0], [0.5, 0.5, 0.5]])
    d = hand_sdf(caps, pts, smoothness=0.0)
    np.testing.assert_allclose(d[:2], [-0.01, -0.02], atol=1e-12)
    g_pts = jax.grad(lambda x: jnp.sum(hand_sdf(caps, x)))(pts)
    g_caps = jax.grad(lambda c: jnp.sum(hand_sdf(c, pts)))(caps)
    for g in (g_pts, g_caps.start, g_caps.end, g_caps.radius):
        assert np.all(np.isfinite(np.asarray(g)))


def test_batched_capsules_match_loop_and_jit(hand):
    rng = np.random.default_rng(3)
    pose = jnp.asarray(rng.normal(scale=0.3, size=(3, 45)))
    capsules = jax.jit(
        lambda m, p: hand_capsules(m, hand_forward(m, jnp.zeros(10), p, 0.0 * p[..., :3], 0.0))
    )
    caps = capsules(hand, pose)
    pts = jnp.asarray(rng.normal(scale=0.05, size=(3, 40, 3))) + caps.start[:, :1]
    batched = jax.jit(hand_sdf)(caps, pts)
    for t in range(3):
        single = capsules(hand, pose[t])
        np.testing.assert_allclose(single.radius, caps.radius[t], atol=1e-12)
        np.testing.assert_allclose(batched[t], hand_sdf(single, pts[t]), atol=1e-12)
