"""Temporal guidance of a flow-matching sampler, on analytic velocity fields."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from grag_jax.stages import guided_velocity, sample_flow, sample_sequence, temporal_guidance

A = 1.5  # rate of the linear test field v(x) = A (y - x)


def linear_field(x, tau, cond):
    return A * (cond - x)


def closed_form(x0, y, p, lam, tau=1.0):
    """Solution of x' = A (y - x) - lam (x - p) at tau."""
    rate = A + lam
    x_inf = (A * y + lam * p) / rate
    return x_inf + (x0 - x_inf) * np.exp(-rate * tau)


def test_guidance_step_on_pytrees():
    v = {"t": jnp.ones(3), "r": jnp.zeros((2, 2))}
    x = {"t": jnp.full(3, 2.0), "r": jnp.ones((2, 2))}
    p = {"t": jnp.zeros(3), "r": jnp.ones((2, 2))}
    out = temporal_guidance(v, x, p, 0.5)
    np.testing.assert_allclose(out["t"], 0.0)
    np.testing.assert_allclose(out["r"], 0.0)
    fn = guided_velocity(lambda x, tau, c: jax.tree.map(jnp.ones_like, x), p, 0.5)
    np.testing.assert_allclose(fn(x, 0.0)["t"], 0.0)


@pytest.mark.parametrize("method,steps,tol", [("euler", 4000, 2e-3), ("heun", 400, 1e-5)])
def test_guided_ode_matches_closed_form(method, steps, tol):
    rng = np.random.default_rng(0)
    x0, y, p = rng.normal(size=(3, 8))
    for lam in (0.0, 0.5, 2.0, 8.0):
        out = sample_flow(
            linear_field,
            jnp.asarray(x0),
            cond=jnp.asarray(y),
            x_prev=jnp.asarray(p),
            lambda_temp=lam,
            num_steps=steps,
            method=method,
        )
        np.testing.assert_allclose(np.asarray(out), closed_form(x0, y, p, lam), atol=tol)


def test_stronger_guidance_stays_closer_to_previous_latent():
    rng = np.random.default_rng(1)
    y, p = rng.normal(size=(2, 16))
    x0 = p + 0.1 * rng.normal(size=16)  # start near the previous frame, as a tracker would
    dists = []
    for lam in (0.0, 0.25, 1.0, 4.0, 16.0):
        out = sample_flow(
            linear_field,
            jnp.asarray(x0),
            cond=jnp.asarray(y),
            x_prev=jnp.asarray(p),
            lambda_temp=lam,
            num_steps=100,
            method="heun",
        )
        dists.append(float(jnp.linalg.norm(out - p)))
    assert all(a > b for a, b in zip(dists, dists[1:], strict=False)), dists


def test_zero_lambda_is_exactly_unguided():
    rng = np.random.default_rng(2)
    x0, y, p = (jnp.asarray(a) for a in rng.normal(size=(3, 5)))

    def nonlinear(x, tau, cond):
        return jnp.sin(3.0 * x) * (1.0 + tau) + cond

    for method in ("euler", "heun"):
        unguided = sample_flow(nonlinear, x0, cond=y, num_steps=30, method=method)
        guided = sample_flow(
            nonlinear, x0, cond=y, x_prev=p, lambda_temp=0.0, num_steps=30, method=method
        )
        np.testing.assert_array_equal(np.asarray(guided), np.asarray(unguided))


def test_sequence_sampling_jit_vmap_and_smoothing():
    rng = np.random.default_rng(3)
    frames, dim = 12, 6
    targets = np.cumsum(0.05 * rng.normal(size=(frames, dim)), axis=0)
    targets[5] += 3.0  # one frame with a wild observation
    noise = rng.normal(size=(frames, dim))

    def run(lam):
        return sample_sequence(
            linear_field,
            jnp.asarray(noise),
            conds=jnp.asarray(targets),
            lambda_temp=lam,
            num_steps=40,
            method="heun",
        )

    free = np.asarray(run(0.0))
    smooth = np.asarray(jax.jit(run)(4.0))
    jump = lambda x: np.sum(np.linalg.norm(np.diff(x, axis=0), axis=1))  # noqa: E731
    assert jump(smooth) < jump(free)
    # Frame 0 has no previous frame: identical with and without guidance.
    np.testing.assert_allclose(smooth[0], free[0], atol=1e-12)
    # lambda 0 reproduces independent per-frame sampling.
    per_frame = jax.vmap(
        lambda x, c: sample_flow(linear_field, x, cond=c, num_steps=40, method="heun")
    )(noise, targets)
    np.testing.assert_allclose(free, np.asarray(per_frame), atol=1e-12)


def test_gradient_through_sampler_is_finite():
    x0 = jnp.linspace(-1.0, 1.0, 4)

    def loss(lam):
        out = sample_flow(
            linear_field, x0, cond=jnp.ones(4), x_prev=jnp.zeros(4), lambda_temp=lam, num_steps=20
        )
        return jnp.sum(out**2)

    g = jax.grad(loss)(0.7)
    eps = 1e-6
    fd = (loss(0.7 + eps) - loss(0.7 - eps)) / (2 * eps)
    assert np.isfinite(g) and abs(g - fd) < 1e-6 * max(1.0, abs(fd))


def test_bad_method_raises():
    with pytest.raises(ValueError, match="method"):
        sample_flow(linear_field, jnp.zeros(2), cond=jnp.zeros(2), method="rk4")
