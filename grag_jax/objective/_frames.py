"""Per-frame evaluation of a scalar loss with its gradient computed in the same pass.

Most of the objective is a sum over the frames of a window of a scalar that depends on that
frame's variables only (the smoothness term is the exception). Left to plain autodiff, the
reverse pass of such a sum keeps every intermediate of every frame alive until the backward
sweep: on a CPU the pair arrays of the SoG term alone are 8 x 2000 x 64 floats per array, far
beyond the caches, and the objective becomes memory bound (about 45 ms per value and gradient
of a paper-sized window on two cores). :func:`map_frames` instead computes each frame's value
*and gradient* together (``jax.value_and_grad`` inside a ``custom_jvp`` rule), one frame at a
time (``lax.map``) or all at once (``vmap``, for accelerators). The linearisation then only
keeps the per-frame gradients, the working set of a frame stays in cache, and the result is
the same function with the same first derivatives (forward and reverse mode; second
derivatives differentiate the rule, so they are correct too).

Only ``variables`` are differentiated. ``frame_data`` and ``shared`` are constants: they pass
through ``stop_gradient`` here, so a derivative with respect to them is zero by construction,
never silently dropped. The auxiliary outputs (the per-term breakdown) carry no derivative.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = ["FRAME_LOOPS", "map_frames", "resolve_frame_loop", "split_frames"]

#: ``"map"``: frames one after another (``lax.map``: the cache-friendly order on a CPU);
#: ``"vmap"``: all frames as one batched program (GPUs); ``"auto"``: ``"map"`` on the CPU
#: backend, ``"vmap"`` elsewhere.
FRAME_LOOPS = ("auto", "map", "vmap")


def resolve_frame_loop(loop: str) -> str:
    """``"map"`` or ``"vmap"`` for a :data:`FRAME_LOOPS` choice on the default backend."""
    if loop not in FRAME_LOOPS:
        raise ValueError(f"frame loop must be one of {FRAME_LOOPS}, got {loop!r}")
    if loop == "auto":
        return "map" if jax.default_backend() == "cpu" else "vmap"
    return loop


def _with_gradient_in_primal(fn: Callable) -> Callable:
    @jax.custom_jvp
    def wrapped(variables, frame_data, shared):
        return fn(variables, frame_data, shared)

    @wrapped.defjvp
    def wrapped_jvp(primals, tangents):
        variables, frame_data, shared = primals
        (value, aux), grad = jax.value_and_grad(fn, has_aux=True)(variables, frame_data, shared)
        leaves_g = jax.tree.leaves(grad)
        leaves_t = jax.tree.leaves(tangents[0])
        tangent = sum(jnp.vdot(g, t) for g, t in zip(leaves_g, leaves_t, strict=True))
        return (value, aux), (tangent, jax.tree.map(jnp.zeros_like, aux))

    return wrapped


def map_frames(
    fn: Callable[[Any, Any, Any], tuple[jax.Array, Any]],
    variables: Any,
    frame_data: Any,
    shared: Any,
    *,
    loop: str = "auto",
) -> tuple[jax.Array, Any]:
    """``fn(variables[t], frame_data[t], shared) -> (scalar, aux)`` for every frame ``t``.

    ``variables`` and ``frame_data`` are pytrees with a leading frame axis; ``shared`` is the
    same for every frame. Returns the stacked values ``[T]`` and auxiliary outputs. The values
    are differentiable in ``variables`` (see the module docstring); ``loop`` is a
    :data:`FRAME_LOOPS` choice and changes speed, not results.
    """
    const = jax.lax.stop_gradient
    frame_data = jax.tree.map(const, frame_data)
    shared = jax.tree.map(const, shared)
    one = _with_gradient_in_primal(fn)
    if resolve_frame_loop(loop) == "map":
        return jax.lax.map(lambda xs: one(xs[0], xs[1], shared), (variables, frame_data))
    return jax.vmap(one, in_axes=(0, 0, None))(variables, frame_data, shared)


def split_frames(fn: Callable, frame_args: Any, shared: Any, *, devices: int = 1) -> Any:
    """``fn(*frame_args, shared)`` with the frame axis spread over ``devices`` host devices.

    The data terms of a window are a sum over its frames, so its frames can be evaluated on
    several devices at once: the window's frames are split into ``devices`` equal blocks
    (``shard_map`` over a ``"frames"`` axis), each device evaluates ``fn`` on its block and
    every output leaf (which must have the frame axis first) is joined again. This is how a
    window solved on its own (the paper's sequential order) uses every core of a CPU split
    into devices (`grag_jax.runtime.use_cpu_devices`). ``devices <= 1`` calls ``fn`` as it
    is. Only arrays cross the split; everything else in the arguments is closed over.
    """
    if devices <= 1:
        return fn(*frame_args, shared)
    available = jax.devices()
    if devices > len(available):
        raise ValueError(f"split_frames: {devices} devices asked for, {len(available)} present")
    frames = int(jax.tree.leaves(frame_args)[0].shape[0])
    if frames % devices:
        raise ValueError(f"split_frames: {frames} frames do not split into {devices} devices")
    arrays, static = eqx.partition((frame_args, shared), eqx.is_array)
    mesh = Mesh(np.asarray(available[:devices]), ("frames",))
    specs = (
        jax.tree.map(lambda _: PartitionSpec("frames"), arrays[0]),
        jax.tree.map(lambda _: PartitionSpec(), arrays[1]),
    )

    def block(arrs):
        args, shared_block = eqx.combine(arrs, static)
        return fn(*args, shared_block)

    replicated = NamedSharding(mesh, PartitionSpec())
    pin = lambda tree: jax.tree.map(lambda a: jax.lax.with_sharding_constraint(a, replicated), tree)
    out = jax.shard_map(block, mesh=mesh, in_specs=(specs,), out_specs=PartitionSpec("frames"))(
        pin(arrays)
    )
    return pin(out)
