"""Stage 2 temporal guidance for a flow-matching sampler, independent of the model.

SAM 3D predicts a velocity ``v = dX/dtau`` for its layout latents X (flow time tau from 0 to 1).
The paper biases it towards the previous video frame's latent ``X_prev``:

    v_guided = v - lambda_temp (X - X_prev),

a spring that damps abrupt latent changes unless the observation supports them. Here the
velocity is any JAX function ``velocity_fn(x, tau, cond) -> v`` on a pytree of arrays, so a
user with the real model wraps it (e.g. through a host callback, or a JAX port) and the same
sampler runs; with ``lambda_temp = 0`` the guided sampler is exactly the unguided one.

The samplers are fixed-step explicit integrators (Euler, as flow-matching samplers commonly
use, or Heun) written with `jax.lax.scan`, so they jit, vmap and differentiate.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

__all__ = [
    "guided_velocity",
    "sample_flow",
    "sample_sequence",
    "temporal_guidance",
]

PyTree = Any
VelocityFn = Callable[[PyTree, Any, Any], PyTree]


def temporal_guidance(
    velocity: PyTree, x: PyTree, x_prev: PyTree, lambda_temp: float | jax.Array
) -> PyTree:
    """One guidance step: ``velocity - lambda_temp * (x - x_prev)``, leaf by leaf."""
    return jax.tree.map(lambda v, a, b: v - lambda_temp * (a - b), velocity, x, x_prev)


def guided_velocity(
    velocity_fn: VelocityFn, x_prev: PyTree, lambda_temp: float | jax.Array
) -> VelocityFn:
    """Wrap ``velocity_fn(x, tau, cond)`` with the temporal spring towards ``x_prev``."""

    def fn(x, tau, cond=None):
        return temporal_guidance(velocity_fn(x, tau, cond), x, x_prev, lambda_temp)

    return fn


def _axpy(a, x, y):
    return jax.tree.map(lambda xi, yi: yi + a * xi, x, y)


def sample_flow(
    velocity_fn: VelocityFn,
    x_init: PyTree,
    *,
    cond: Any = None,
    x_prev: PyTree | None = None,
    lambda_temp: float | jax.Array = 0.0,
    num_steps: int = 25,
    tau0: float = 0.0,
    tau1: float = 1.0,
    method: str = "euler",
) -> PyTree:
    """Integrate ``dx/dtau = v(x, tau, cond)`` (guided when ``x_prev`` is given) from tau0 to tau1.

    Args:
        velocity_fn: ``(x, tau, cond) -> dx/dtau`` with the structure of ``x``.
        x_init: the latent at ``tau0`` (noise, for a flow-matching sampler).
        cond: passed through to ``velocity_fn`` (the frame's observation).
        x_prev: the previous frame's final latent; ``None`` disables guidance.
        lambda_temp: guidance strength; 0 gives the unguided solution exactly.
        num_steps: fixed number of integrator steps.
        method: ``"euler"`` or ``"heun"`` (second order, two velocity calls per step).
    """
    if method not in ("euler", "heun"):
        raise ValueError(f"method must be 'euler' or 'heun', got {method!r}")
    if num_steps < 1:
        raise ValueError(f"num_steps must be >= 1, got {num_steps}")
    fn = velocity_fn if x_prev is None else guided_velocity(velocity_fn, x_prev, lambda_temp)
    dtype = jax.tree.leaves(x_init)[0].dtype
    dtype = dtype if jnp.issubdtype(dtype, jnp.floating) else jnp.float32
    dt = (tau1 - tau0) / num_steps
    taus = tau0 + dt * jnp.arange(num_steps, dtype=dtype)

    def step(x, tau):
        v = fn(x, tau, cond)
        if method == "euler":
            return _axpy(dt, v, x), None
        x_pred = _axpy(dt, v, x)
        v_next = fn(x_pred, tau + dt, cond)
        v_mean = jax.tree.map(lambda a, b: 0.5 * (a + b), v, v_next)
        return _axpy(dt, v_mean, x), None

    x_final, _ = jax.lax.scan(step, x_init, taus)
    return x_final


def sample_sequence(
    velocity_fn: VelocityFn,
    x_inits: PyTree,
    *,
    conds: Any = None,
    lambda_temp: float | jax.Array = 0.0,
    num_steps: int = 25,
    method: str = "euler",
) -> PyTree:
    """Sample one latent per frame, each guided towards the previous frame's result.

    ``x_inits`` (and ``conds``, if given) carry a leading frame axis. Frame 0 has no previous
    frame and is sampled unguided; frame t uses the final latent of frame t - 1 as ``x_prev``.
    Returns the final latents with the same leading frame axis.
    """
    first_init = jax.tree.map(lambda a: a[0], x_inits)
    rest_init = jax.tree.map(lambda a: a[1:], x_inits)
    first_cond = None if conds is None else jax.tree.map(lambda a: a[0], conds)
    rest_cond = None if conds is None else jax.tree.map(lambda a: a[1:], conds)
    kwargs = dict(num_steps=num_steps, method=method)
    first = sample_flow(velocity_fn, first_init, cond=first_cond, **kwargs)

    def frame(prev, inputs):
        x0, cond = inputs
        x = sample_flow(velocity_fn, x0, cond=cond, x_prev=prev, lambda_temp=lambda_temp, **kwargs)
        return x, x

    _, rest = jax.lax.scan(frame, first, (rest_init, rest_cond))
    return jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), first, rest)
