"""The hand forward pass over many frames at once, compiled once (numpy in, numpy out).

Synthesis, evaluation and the viewer all pose a whole sequence's hand from its parameters;
this is the one place that does it.
"""

from __future__ import annotations

import numpy as np

from ._forward import hand_forward

__all__ = ["posed_hand"]

_PAD = 32


_JIT_CACHE: dict = {}


def posed_hand(
    model,
    betas: np.ndarray,
    pose: np.ndarray,
    orient: np.ndarray | None = None,
    transl: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Hand vertices [B, V, 3] and joints [B, 21, 3] for a batch of parameters (numpy, float64).

    Batches are padded to a multiple of 32 and run through one jitted forward pass, so a whole
    sequence costs one compilation instead of an eager op-by-op evaluation.
    """
    import equinox as eqx
    import jax.numpy as jnp

    pose = np.atleast_2d(np.asarray(pose, np.float64))
    b = len(pose)
    orient = np.zeros((b, 3)) if orient is None else np.atleast_2d(orient)
    transl = np.zeros((b, 3)) if transl is None else np.atleast_2d(transl)
    padded = -(-b // _PAD) * _PAD
    pad = lambda x: np.concatenate([x, np.zeros((padded - b,) + x.shape[1:])])  # noqa: E731
    fn = _JIT_CACHE.get("forward")
    if fn is None:
        fn = eqx.filter_jit(
            lambda m, be, p, o, t: (lambda out: (out.vertices, out.joints))(
                hand_forward(m, be, p, o, t)
            )
        )
        _JIT_CACHE["forward"] = fn
    v, j = fn(
        model,
        jnp.asarray(np.asarray(betas, np.float64)),
        jnp.asarray(pad(pose)),
        jnp.asarray(pad(orient)),
        jnp.asarray(pad(transl)),
    )
    return np.asarray(v, np.float64)[:b], np.asarray(j, np.float64)[:b]
