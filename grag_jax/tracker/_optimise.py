"""One window's optimisation: AdamW with per-variable learning rates inside ``lax.scan``.

The paper's optimiser (Supp. "Optimizer settings"): AdamW, betas (0.9, 0.95), weight decay 0,
no gradient clipping, a learning rate per variable, and after every step the two shared
scales clamped to a range around their initial values. The learning rates and clamp bounds
are dynamic (arrays in the pytree), so changing them never recompiles; the number of steps is
static. ``optimise_window`` is pure and vmappable over a leading window (or sequence) axis.

Alternatives from optimistix (``solver="bfgs"`` or ``"nonlinear_cg"``) run the same
``fn(y, args)``; their scales are clamped once, at the end (optimistix has no per-step hook).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import optax
from jaxtyping import Array, Float

from ..config import LR_SCHEDULES, OptimizerConfig
from ..objective import HandVariables, ObjectiveArgs, WindowVariables, stage3_objective

__all__ = [
    "WINDOW_STATUSES",
    "ScaleBounds",
    "learning_rates",
    "parallel_hand_factors",
    "parallel_object_factors",
    "sequential_object_factors",
    "optimise_window",
    "optimise_window_optimistix",
    "window_status",
]


class ScaleBounds(eqx.Module):
    """Clamp ranges of the shared scales (absolute values; the object's and the hands'
    computed from their initial values, the depth map's around 1, its metric reading).

    ``other_hand``: the (low, high) of a two-hand window's second hand, from its own initial
    scale and the tracked hand's clamp factors (None: a single-hand window, whose bounds and
    program are as before two hands existed)."""

    object_low: Float[Array, ""]
    object_high: Float[Array, ""]
    hand_low: Float[Array, ""]
    hand_high: Float[Array, ""]
    depth_low: Float[Array, ""]
    depth_high: Float[Array, ""]
    other_hand: tuple[Float[Array, ""], Float[Array, ""]] | None = None

    @classmethod
    def around(
        cls, object_scale, hand_scale, config: OptimizerConfig, other_hand_scale=None
    ) -> ScaleBounds:
        """``[low, high] x initial`` for each scale, as the paper clamps them (the second
        hand's, when ``other_hand_scale`` is given, with the hand's factors)."""
        ol, oh = config.object_scale_clamp
        hl, hh = config.hand_scale_clamp
        dl, dh = config.depth_scale_clamp
        object_scale = jnp.asarray(object_scale)
        hand_scale = jnp.asarray(hand_scale)
        one = jnp.ones_like(object_scale)
        other = None
        if other_hand_scale is not None:
            other_hand_scale = jnp.asarray(other_hand_scale)
            other = (hl * other_hand_scale, hh * other_hand_scale)
        return cls(
            ol * object_scale,
            oh * object_scale,
            hl * hand_scale,
            hh * hand_scale,
            dl * one,
            dh * one,
            other,
        )

    def apply(self, y: WindowVariables) -> WindowVariables:
        y = eqx.tree_at(
            lambda v: (v.object_scale, v.hand_scale, v.depth_scale),
            y,
            (
                jnp.clip(y.object_scale, self.object_low, self.object_high),
                jnp.clip(y.hand_scale, self.hand_low, self.hand_high),
                jnp.clip(y.depth_scale, self.depth_low, self.depth_high),
            ),
        )
        if y.other_hand is None:
            return y
        if self.other_hand is None:
            raise ValueError("ScaleBounds: a two-hand window needs the other hand's bounds")
        low, high = self.other_hand
        return eqx.tree_at(lambda v: v.other_hand.scale, y, jnp.clip(y.other_hand.scale, low, high))


def learning_rates(
    config: OptimizerConfig,
    like: WindowVariables,
    *,
    object_factors: tuple[float, float, float] = (1.0, 1.0, 1.0),
    hand_factors: tuple[float, float] = (1.0, 1.0),
    depth_factor: float = 1.0,
) -> WindowVariables:
    """A pytree shaped like the variables holding each variable's learning rate (scalars).

    ``object_factors`` multiply the object's (rotation, translation, scale) rates, for
    windows that must make a larger correction in their steps than the paper's sequential
    windows: a sequential window inherits the corrections of every earlier one, so the
    paper's rates need only follow the motion, while AdamW moves a parameter by at most about
    one rate per step (100 steps at the paper's rotation rate are 4.6 degrees). Parallel
    windows start from the initialisation (`parallel_object_factors`), and an online frame
    gets a few pushes' steps (`OnlineConfig.object_lr_factor`); both measured in README.
    ``hand_factors`` multiply the hand's (articulation, translation) rates, for the same
    reason (`parallel_hand_factors`). ``depth_factor`` multiplies the depth map's scale
    rate (a parallel window estimates it afresh, as it does the object's scale).

    A two-hand window's second hand (``like.other_hand``) takes the tracked hand's rates,
    group by group: articulation, orientation, translation and scale.
    """
    dtype = like.object_translation.dtype
    lr = lambda value: jnp.asarray(value, dtype)
    rotation, translation, scale = object_factors
    articulation_factor, hand_translation_factor = hand_factors
    hand_pose = lr(articulation_factor * config.lr_hand_articulation)
    hand_translation = lr(hand_translation_factor * config.lr_hand_translation)
    other = None
    if like.other_hand is not None:
        other = HandVariables(
            pose=hand_pose,
            orient=lr(config.lr_hand_orientation),
            translation=hand_translation,
            scale=lr(config.lr_hand_scale),
        )
    return WindowVariables(
        object_rotation=lr(rotation * config.lr_object_rotation),
        object_translation=lr(translation * config.lr_object_translation),
        object_scale=lr(scale * config.lr_object_scale),
        hand_pose=hand_pose,
        hand_orient=lr(config.lr_hand_orientation),
        hand_translation=hand_translation,
        hand_scale=lr(config.lr_hand_scale),
        depth_scale=lr(depth_factor * config.lr_depth_scale),
        other_hand=other,
    )


def parallel_object_factors(config: OptimizerConfig) -> tuple[float, float, float]:
    """The object's rate factors of a parallel-mode window, which starts from the
    initialisation: rotation times ``parallel_object_lr_factor``, scale times
    ``parallel_object_scale_factor``, translation as the paper's (raising it too made the
    translation worse; README, "Modes"). The scale goes fastest: while it lags, the image
    terms fit a wrongly sized object's outline by turning it (docs/OBJECTIVE.md, "Why the
    object rotation improves little")."""
    return (config.parallel_object_lr_factor, 1.0, config.parallel_object_scale_factor)


def parallel_hand_factors(config: OptimizerConfig) -> tuple[float, float]:
    """The hand's (articulation, translation) rate factors of a parallel-mode window, both
    ``parallel_hand_lr_factor``: at the paper's rates a window's 100 steps move a joint by
    at most 0.04 rad and the hand by 9 cm, and Stage 2 can place a hand 15 cm too near the
    camera (docs/OBJECTIVE.md, "A hand that starts at the wrong distance"). The orientation
    keeps the paper's rate (not measured otherwise). A sequential window inherits its
    predecessor's correction and keeps the paper's rates (`(1, 1)`)."""
    return (config.parallel_hand_lr_factor, config.parallel_hand_lr_factor)


def sequential_object_factors(config: OptimizerConfig) -> tuple[float, float, float]:
    """The object's rate factors of a sequential-mode window, which starts from its
    predecessor's result: the scale (and so the depth map's scale, see `solve_tasks`) times
    ``sequential_object_scale_factor`` (a scale is one number per window, and 100 steps at
    the paper's rate move it by at most 10 %, less than the asset's size error; README,
    "Modes"), rotation and translation as the paper's
    (raising the rotation's too let a mug turn about its axis of symmetry, which the data
    do not see: docs/OBJECTIVE.md, "Why the object rotation improves little")."""
    return (1.0, 1.0, config.sequential_object_scale_factor)


def _adamw(beta1: float, beta2: float, weight_decay: Float[Array, ""]):
    """AdamW without the learning rate (applied per leaf afterwards); decay is decoupled."""
    return optax.chain(
        optax.scale_by_adam(b1=beta1, b2=beta2, eps=1e-8),
        optax.add_decayed_weights(weight_decay),
    )


def optimise_window(
    y0: WindowVariables,
    args: ObjectiveArgs,
    rates: WindowVariables,
    bounds: ScaleBounds,
    *,
    steps: int,
    beta1: float = 0.9,
    beta2: float = 0.95,
    weight_decay: float | Array = 0.0,
    lr_schedule: str = "constant",
) -> tuple[WindowVariables, Float[Array, " steps"]]:
    """Run ``steps`` AdamW steps from ``y0``; return the best variables and loss per step.

    ``lr_schedule``: ``"constant"`` (the paper's) or ``"cosine"`` (step k at
    ``(1 + cos(pi k / steps)) / 2`` of each rate: full at the first step, near 0 at the last).

    ``loss[k]`` is the objective at the variables before step k (so ``loss[0]`` is the
    initial value). The returned variables are those with the lowest finite loss among the
    evaluated ones, so a window never ends worse than it started (in its own objective) and
    never returns non-finite values: a step that overshoots or diverges (a NaN loss compares
    false) is simply not taken. :func:`window_status` reads from the history what happened.
    ``steps``, ``beta1`` and ``beta2`` are static (Python numbers); the rest is traced.
    """
    if lr_schedule not in LR_SCHEDULES:
        raise ValueError(f"unknown lr_schedule {lr_schedule!r} (one of {LR_SCHEDULES})")
    dtype = y0.object_translation.dtype
    optimiser = _adamw(beta1, beta2, jnp.asarray(weight_decay, dtype))
    value_and_grad = eqx.filter_value_and_grad(stage3_objective)
    if lr_schedule == "cosine":
        k = jnp.arange(steps, dtype=dtype)
        factors = 0.5 * (1.0 + jnp.cos(jnp.pi * k / steps))
    else:
        factors = jnp.ones(steps, dtype)

    def step(carry, factor):
        y, state, best_y, best_loss = carry
        loss, grads = value_and_grad(y, args)
        better = loss < best_loss  # False for NaN
        best_y = jax.tree.map(lambda a, b: jnp.where(better, a, b), y, best_y)
        best_loss = jnp.where(better, loss, best_loss)
        updates, state = optimiser.update(grads, state, y)
        updates = jax.tree.map(lambda u, lr: -factor * lr * u, updates, rates)
        y = bounds.apply(optax.apply_updates(y, updates))
        return (y, state, best_y, best_loss), loss

    # Derived from y0 (not a constant) so that under shard_map it varies over the batch axis
    # like the loss it is compared with.
    inf = 0.0 * jnp.sum(y0.object_translation) + jnp.inf
    carry = (y0, optimiser.init(y0), y0, inf)
    (_, _, best, _), history = jax.lax.scan(step, carry, factors)
    return best, history


#: Outcome of a window solve, read from its loss history (see :func:`window_status`).
WINDOW_STATUSES = ("improved", "kept_initialisation", "diverged")


def window_status(history) -> str:
    """``"improved"``: some step lowered the loss; ``"kept_initialisation"``: none did (the
    window keeps its initial values); ``"diverged"``: a loss went non-finite (the best finite
    iterate before it is kept)."""
    import numpy as np

    h = np.asarray(history, np.float64)
    if not np.all(np.isfinite(h)):
        return "diverged"
    return "improved" if h.size > 1 and np.min(h[1:]) < h[0] else "kept_initialisation"


def optimise_window_optimistix(
    y0: WindowVariables,
    args: ObjectiveArgs,
    rates: WindowVariables,
    bounds: ScaleBounds,
    *,
    solver: str,
    max_steps: int,
    rtol: float = 1e-6,
    atol: float = 1e-8,
) -> tuple[WindowVariables, Float[Array, " 2"]]:
    """Minimise with an optimistix solver; returns the variables and [initial, final] loss.

    The solver works on dimensionless ``z`` with ``y = y0 + rates * z``: one unit of every
    leaf is one AdamW step's worth of change, so the quasi-Newton methods start from a
    well-scaled problem (metres, radians and scales differ by orders of magnitude).
    """
    import optimistix as optx

    if solver == "bfgs":
        method = optx.BFGS(rtol=rtol, atol=atol)
    elif solver == "nonlinear_cg":
        method = optx.NonlinearCG(rtol=rtol, atol=atol)
    else:
        raise ValueError(f"unknown optimistix solver {solver!r} (use 'bfgs' or 'nonlinear_cg')")
    unscale = lambda z: jax.tree.map(lambda a, lr, dz: a + lr * dz, y0, rates, z)
    scaled = lambda z, a: stage3_objective(unscale(z), a)
    z0 = jax.tree.map(jnp.zeros_like, y0)
    solution = optx.minimise(scaled, method, z0, args, max_steps=max_steps, throw=False)
    y = bounds.apply(unscale(solution.value))
    history = jnp.stack([stage3_objective(y0, args), stage3_objective(y, args)])
    # Never worse than the start, never non-finite: otherwise keep the initial values.
    better = history[1] < history[0]
    y = jax.tree.map(lambda a, b: jnp.where(better, a, b), y, y0)
    return y, history
