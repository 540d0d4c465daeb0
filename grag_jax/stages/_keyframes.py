"""Stage 1 keyframe selection: saddle-balanced cost plus a greedy diversity penalty.

From the paper's supplementary (after Depth Anything 3's ``saddle_balanced`` reference-view
strategy). Each frame t has a global descriptor f_t (DINOv2 [CLS] from the DA3 encoder, or
the colour-histogram fallback of `color_histogram_descriptors`). With S the cosine-similarity
matrix between descriptors:

* mean similarity ``S_bar_t = 1/(T-1) sum_{s != t} S_ts``,
* feature norm ``n_t = |f_t|_2``, feature variance ``nu_t = Var(f_t)`` over dimensions,

each min-max normalised over the sequence, give the balance cost
``C_bal(t) = |S_bar_t - 0.5| + |n_t - 0.5| + |nu_t - 0.5|`` (frames near the centre of the
distribution are preferred: extreme [CLS] norms or variances indicate unstable activations or
weak views). Selection is greedy: the first keyframe minimises ``C_bal``; each next one
minimises ``C_bal(t) + lambda_div max_{s in V} S_ts`` over the frames not yet chosen.

Choices where the paper is silent: a statistic that is constant over the sequence normalises
to 0.5 (it then costs nothing and decides nothing); frames marked invalid (e.g. object not
visible) are excluded from the statistics and never selected; ``lambda_div`` defaults to 2.0:
an exact duplicate of a chosen keyframe (similarity 1) then costs more than the whole range of
``C_bal`` (0 to 1.5), so a duplicate never wins over a frame whose similarity to every keyframe
is below 0.25.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

__all__ = [
    "KeyframeCosts",
    "color_histogram_descriptors",
    "keyframe_costs",
    "select_keyframes",
]


class KeyframeCosts(eqx.Module):
    """The per-frame statistics behind the balance cost (all min-max normalised to [0, 1])."""

    similarity: Float[Array, "frames frames"]
    mean_similarity: Float[Array, " frames"]
    norm: Float[Array, " frames"]
    variance: Float[Array, " frames"]
    balance: Float[Array, " frames"]


def _minmax(x: Array, valid: Array) -> Array:
    big = jnp.finfo(x.dtype).max
    lo = jnp.min(jnp.where(valid, x, big))
    hi = jnp.max(jnp.where(valid, x, -big))
    span = hi - lo
    constant = span <= 1e-12 * jnp.maximum(1.0, jnp.abs(hi))
    return jnp.where(constant, 0.5, (x - lo) / jnp.where(constant, 1.0, span))


def keyframe_costs(
    features: Float[ArrayLike, "frames dim"], valid: Bool[ArrayLike, " frames"] | None = None
) -> KeyframeCosts:
    """Cosine similarities and the saddle-balanced cost of every frame (see module docs)."""
    f = jnp.asarray(features)
    if not jnp.issubdtype(f.dtype, jnp.floating):
        f = f.astype(jnp.float32)
    if f.ndim != 2:
        raise ValueError(f"features must be [frames, dim], got shape {f.shape}")
    num = f.shape[0]
    valid = jnp.ones(num, bool) if valid is None else jnp.asarray(valid, bool)
    norm_sq = jnp.sum(f**2, axis=-1)
    nonzero = norm_sq > 0.0
    norm = jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, norm_sq, 1.0)), 0.0)
    unit = f / jnp.where(nonzero, norm, 1.0)[:, None]
    sim = unit @ unit.T
    others = valid[None, :] & ~jnp.eye(num, dtype=bool)
    count = jnp.maximum(jnp.sum(others, axis=1), 1)
    mean_sim = jnp.sum(jnp.where(others, sim, 0.0), axis=1) / count
    variance = jnp.var(f, axis=-1)
    s_n = _minmax(mean_sim, valid)
    n_n = _minmax(norm, valid)
    v_n = _minmax(variance, valid)
    balance = jnp.abs(s_n - 0.5) + jnp.abs(n_n - 0.5) + jnp.abs(v_n - 0.5)
    return KeyframeCosts(sim, s_n, n_n, v_n, balance)


def select_keyframes(
    features: Float[ArrayLike, "frames dim"],
    k: int = 4,
    *,
    lambda_div: float = 2.0,
    valid: Bool[ArrayLike, " frames"] | None = None,
) -> Int[np.ndarray, " k"]:
    """Indices of ``k`` keyframes, in the order the greedy selection picks them.

    Args:
        features: one descriptor per frame, e.g. DINOv2 [CLS] tokens ``[T, 1024]``.
        k: number of keyframes (4 in the paper).
        lambda_div: weight of the diversity penalty ``max_{s in V} S_ts``.
        valid: frames allowed as keyframes (default all); at least ``k`` must be valid.
    """
    f = np.asarray(features)
    num = f.shape[0] if f.ndim == 2 else -1
    valid_np = np.ones(max(num, 0), bool) if valid is None else np.asarray(valid, bool)
    if f.ndim != 2:
        raise ValueError(f"features must be [frames, dim], got shape {f.shape}")
    if valid_np.shape != (num,):
        raise ValueError(f"valid must have shape ({num},), got {valid_np.shape}")
    if not 1 <= k <= int(valid_np.sum()):
        raise ValueError(f"cannot select k={k} keyframes from {int(valid_np.sum())} valid frames")
    chosen = _greedy(jnp.asarray(f), jnp.asarray(valid_np), k, float(lambda_div))
    return np.asarray(chosen, dtype=np.int64)


@eqx.filter_jit
def _greedy(features: Array, valid: Array, k: int, lambda_div: float) -> Array:
    costs = keyframe_costs(features, valid)
    num = features.shape[0]
    inf = jnp.asarray(jnp.inf, costs.balance.dtype)

    def step(carry, _):
        taken, max_sim, first = carry
        penalty = jnp.where(first, 0.0, lambda_div * max_sim)
        total = jnp.where(valid & ~taken, costs.balance + penalty, inf)
        pick = jnp.argmin(total)
        max_sim = jnp.maximum(max_sim, costs.similarity[pick])
        return (taken.at[pick].set(True), max_sim, jnp.asarray(False)), pick

    init = (jnp.zeros(num, bool), jnp.full(num, -inf), jnp.asarray(True))
    _, picks = jax.lax.scan(step, init, None, length=k)
    return picks


def color_histogram_descriptors(
    rgb: ArrayLike, mask: ArrayLike, *, bins: int = 8, min_pixels: int = 16
) -> tuple[Float[np.ndarray, "frames dim"], Bool[np.ndarray, " frames"]]:
    """Model-free frame descriptors: the joint RGB histogram of the masked object.

    A stand-in for [CLS] features when no encoder is available: views of the object that show
    different sides usually show different colour distributions, and the histogram's norm and
    variance grow with how concentrated the colours are, playing the role of the [CLS]
    statistics in the balance cost.

    Args:
        rgb: ``[T, H, W, 3]`` uint8 frames.
        mask: ``[T, H, W]`` boolean object masks.
        bins: bins per channel (the descriptor has ``bins**3`` entries).
        min_pixels: frames with fewer mask pixels get a zero descriptor and ``valid=False``.

    Returns:
        ``(descriptors [T, bins**3]`` L1-normalised, ``valid [T])``.
    """
    rgb = np.asarray(rgb)
    mask = np.asarray(mask, bool)
    if rgb.ndim != 4 or rgb.shape[-1] != 3 or mask.shape != rgb.shape[:3]:
        raise ValueError(f"expected rgb [T,H,W,3] and mask [T,H,W], got {rgb.shape}, {mask.shape}")
    quant = (rgb.astype(np.int64) * bins) // 256
    codes = (quant[..., 0] * bins + quant[..., 1]) * bins + quant[..., 2]
    out = np.zeros((rgb.shape[0], bins**3), np.float64)
    valid = np.zeros(rgb.shape[0], bool)
    for t in range(rgb.shape[0]):
        picked = codes[t][mask[t]]
        if picked.size < min_pixels:
            continue
        hist = np.bincount(picked, minlength=bins**3).astype(np.float64)
        out[t] = hist / hist.sum()
        valid[t] = True
    return out, valid
