"""The unbiased depth and contact reductions, and the optimiser's never-worse guarantee."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads
from objective_synth import make_window, objective_value

from grag_jax.objective import TERM_NAMES
from grag_jax.objective._contact import beyond_margin_sq, closest_mean
from grag_jax.objective._depth import depth_frame_loss, depth_residual_frame_loss


def test_closest_mean_is_the_mean_of_the_smallest_values():
    rng = np.random.default_rng(0)
    for dtype in (jnp.float32, jnp.float64):
        d2 = jnp.asarray(rng.uniform(size=97), dtype)
        for fraction in (0.0, 0.01, 0.1, 0.5, 1.0):
            k = max(1, int(np.ceil(fraction * 97)))  # 0: the smallest value alone
            expected = np.sort(np.asarray(d2))[:k].mean()
            got = jax.jit(closest_mean, static_argnums=1)(d2, fraction)
            np.testing.assert_allclose(float(got), expected, rtol=1e-6)
    d2 = jnp.asarray(rng.uniform(size=40))
    check_grads(lambda x: closest_mean(x, 0.25), (d2,), order=1, modes=("fwd", "rev"))


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_contact_margin_frees_the_first_millimetres_and_is_smooth_beyond(dtype):
    d = np.array([0.0, 0.001, 0.0029, 0.0031, 0.004, 0.02])
    d2 = jnp.asarray(d * d, dtype)
    got = np.asarray(jax.jit(beyond_margin_sq)(d2, 0.003))
    np.testing.assert_allclose(got, np.maximum(d - 0.003, 0.0) ** 2, rtol=1e-4, atol=1e-12)
    # Margin 0 is the paper's squared distance, also at the surface itself (d2 = 0).
    np.testing.assert_allclose(np.asarray(beyond_margin_sq(d2, 0.0)), d * d, rtol=1e-5)
    # Eager and jit agree, vmap over margins equals the loop.
    margins = jnp.asarray([0.0, 0.002, 0.01], dtype)
    stacked = jax.vmap(beyond_margin_sq, in_axes=(None, 0))(d2, margins)
    for row, m in zip(stacked, margins, strict=True):
        np.testing.assert_allclose(np.asarray(row), np.asarray(beyond_margin_sq(d2, m)))
    # Finite gradients at the surface and inside the margin, where the value is flat.
    for margin in (0.0, 0.003):
        g = jax.grad(lambda x, m: jnp.sum(beyond_margin_sq(x, m)))(d2, margin)
        assert np.all(np.isfinite(np.asarray(g)))
    g = np.asarray(jax.grad(lambda x: jnp.sum(beyond_margin_sq(x, 0.003)))(d2))
    assert np.all(g[:3] == 0.0) and np.all(g[3:] > 0.0)
    # Finite differences in metres away from the kink, in the dtype under test (the margin's
    # derivative too: the pull shrinks as the margin grows).
    eps, rtol, atol = (1e-4, 1e-2, 1e-6) if dtype == jnp.float32 else (1e-7, 1e-6, 1e-12)
    away = jnp.asarray([0.004, 0.006, 0.02], dtype)
    f = lambda x, m: jnp.sum(beyond_margin_sq(x * x, m))
    check_grads(
        f, (away, jnp.asarray(0.003, dtype)), order=1, modes=("rev",), eps=eps, rtol=rtol, atol=atol
    )


def test_unbiased_depth_is_zero_at_the_truth_where_the_paper_form_is_not():
    """A grasp: the hand 5 cm nearer than the object, a third of the hand's front-facing points
    hidden behind other fingers (their pixels read a nearer depth). Exact depth everywhere."""
    rng = np.random.default_rng(1)
    z_obj = 0.55 + rng.uniform(-0.02, 0.02, size=300)
    z_hand = 0.50 + rng.uniform(-0.02, 0.02, size=200)
    d_obj = z_obj.copy()
    d_hand = z_hand.copy()
    hidden = rng.uniform(size=200) < 0.33
    d_hand[hidden] -= 0.015  # the occluding finger in front
    vis_o, vis_h = np.ones(300, bool), np.ones(200, bool)
    unbiased = depth_residual_frame_loss(
        jnp.asarray(z_obj), d_obj, vis_o, jnp.asarray(z_hand), d_hand, vis_h, 1.0
    )
    assert float(unbiased) == pytest.approx(0.0, abs=1e-12)
    paper = depth_frame_loss(
        jnp.median(jnp.asarray(z_obj)),
        True,
        jnp.median(jnp.asarray(z_hand)),
        True,
        jnp.asarray([np.median(d_obj), np.median(d_hand)]),
        jnp.asarray([True, True]),
        1.0,
    )
    assert float(paper) > 1e-3  # c_t (z_o - z_h)^2 with 5 cm between them
    # Moving the hand 1 cm away from the camera is seen, and so is its relative depth.
    moved = depth_residual_frame_loss(
        jnp.asarray(z_obj), d_obj, vis_o, jnp.asarray(z_hand + 0.01), d_hand, vis_h, 1.0
    )
    assert float(moved) == pytest.approx(2 * 0.01**2, rel=1e-6)


def test_unbiased_depth_gradients_and_invalid_pixels():
    rng = np.random.default_rng(2)
    z_o = jnp.asarray(0.6 + rng.uniform(-0.02, 0.02, size=51))
    z_h = jnp.asarray(0.5 + rng.uniform(-0.02, 0.02, size=31))
    # Residuals spread out (no ties between the median's neighbours).
    d_o = np.asarray(z_o) - 0.01 + rng.normal(size=51) * 0.005
    d_h = np.asarray(z_h) + 0.004 + rng.normal(size=31) * 0.005
    d_o[:5] = 0.0  # holes
    f = lambda a, b: depth_residual_frame_loss(
        a, d_o, np.ones(51, bool), b, d_h, np.ones(31, bool), 1.0
    )
    check_grads(f, (z_o, z_h), order=1, modes=("fwd", "rev"), eps=1e-7)
    # No valid pixel: the term is 0 and its gradient finite (not NaN) at the empty selection.
    g = jax.grad(
        lambda a: depth_residual_frame_loss(
            a, np.zeros(51), np.ones(51, bool), z_h, np.zeros(31), np.ones(31, bool), 1.0
        )
    )(z_o)
    assert np.all(np.isfinite(np.asarray(g)))


def test_depth_scale_reads_the_map_scaled_and_has_its_derivative():
    """Both depth forms read the map as ``depth_scale * D``: a map 8 % too near, read with
    1 / 0.92, gives the true map's value; the scale's derivative matches finite differences
    (float64 and float32) and the map itself receives none."""
    rng = np.random.default_rng(3)
    z_o = 0.6 + rng.uniform(-0.02, 0.02, size=41)
    z_h = 0.5 + rng.uniform(-0.02, 0.02, size=23)
    d_o = z_o - 0.01 + rng.normal(size=41) * 0.005
    d_h = z_h + 0.004 + rng.normal(size=23) * 0.005
    vis_o, vis_h = np.ones(41, bool), np.ones(23, bool)

    def unbiased(scale, map_factor=1.0, dtype=jnp.float64):
        return depth_residual_frame_loss(
            jnp.asarray(z_o, dtype),
            jnp.asarray(map_factor * d_o, dtype),
            vis_o,
            jnp.asarray(z_h, dtype),
            jnp.asarray(map_factor * d_h, dtype),
            vis_h,
            1.0,
            depth_scale=scale,
        )

    def paper(scale, map_factor=1.0):
        medians = jnp.asarray([np.median(d_o), np.median(d_h)]) * map_factor
        return depth_frame_loss(
            jnp.median(jnp.asarray(z_o)),
            True,
            jnp.median(jnp.asarray(z_h)),
            True,
            medians,
            jnp.asarray([True, True]),
            0.0,
            depth_scale=scale,
        )

    for form in (unbiased, paper):
        truth = float(form(1.0))
        assert float(form(1.0 / 0.92, 0.92)) == pytest.approx(truth, rel=1e-9)
        assert float(form(1.0, 0.92)) != pytest.approx(truth, rel=1e-3)
        check_grads(form, (jnp.asarray(1.03),), order=1, modes=("fwd", "rev"), eps=1e-6)
    # float32, the dtype users run: a central difference against the derivative.
    f32 = lambda s: unbiased(s, dtype=jnp.float32)
    s0, h = jnp.float32(1.03), 1e-3
    fd = (float(f32(s0 + h)) - float(f32(s0 - h))) / (2 * h)
    assert float(jax.grad(f32)(s0)) == pytest.approx(fd, rel=2e-2)
    # The map carries no derivative (it is data, and its pixel lookup is not differentiable).
    g_map = jax.grad(lambda m: unbiased(1.0, m))(1.0)
    assert float(g_map) == 0.0


@pytest.fixture(scope="module")
def window():
    return make_window(num_frames=3)


def test_optimiser_never_ends_worse_and_never_returns_nan(window):
    from grag_jax.config import OptimizerConfig
    from grag_jax.tracker import ScaleBounds, learning_rates, optimise_window, window_status

    y, args, _ = window
    bounds = ScaleBounds.around(y.object_scale, y.hand_scale, OptimizerConfig())
    solve = jax.jit(lambda y0, a, r: optimise_window(y0, a, r, bounds, steps=6))
    start = float(objective_value(y, args))
    # The paper's rates: the loss falls and the returned iterate is the best one seen.
    rates = learning_rates(OptimizerConfig(), y)
    best, history = solve(y, args, rates)
    assert window_status(history) == "improved"
    assert float(objective_value(best, args)) == pytest.approx(float(np.min(history)), rel=1e-9)
    assert float(np.min(history)) < start
    # Absurd rates overshoot at once: the window keeps its initial values, finite.
    huge = jax.tree.map(lambda r: r * 1e6, rates)
    best, history = solve(y, args, huge)
    assert window_status(history) in ("kept_initialisation", "diverged")
    for a, b in zip(jax.tree.leaves(best), jax.tree.leaves(y), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.slow  # two compiles of the window solver for a non-default schedule (~70 s)
def test_cosine_schedule_takes_the_first_step_at_the_full_rate_then_less(window):
    """``lr_schedule="cosine"``: step 0 at the full rate (the same first move as the paper's
    constant rates), later steps smaller (another path); an unknown name is refused."""
    from grag_jax.config import OptimizerConfig
    from grag_jax.tracker import ScaleBounds, learning_rates, optimise_window

    y, args, _ = window
    bounds = ScaleBounds.around(y.object_scale, y.hand_scale, OptimizerConfig())
    rates = learning_rates(OptimizerConfig(), y)
    histories = {
        name: np.asarray(
            jax.jit(
                lambda y0, a, r, name=name: optimise_window(
                    y0, a, r, bounds, steps=4, lr_schedule=name
                )[1]
            )(y, args, rates)
        )
        for name in ("constant", "cosine")
    }
    np.testing.assert_allclose(histories["cosine"][:2], histories["constant"][:2], rtol=1e-12)
    assert not np.allclose(histories["cosine"][2:], histories["constant"][2:], rtol=1e-9)
    with pytest.raises(ValueError, match="unknown lr_schedule 'linear'"):
        optimise_window(y, args, rates, bounds, steps=2, lr_schedule="linear")


def test_the_depth_scale_clamp_binds_around_the_metric_reading(window):
    """The depth map's scale is clamped to ``depth_scale_clamp`` around 1 (not around an
    initial value: a window may start from a carried estimate)."""
    import dataclasses

    from grag_jax.config import OptimizerConfig
    from grag_jax.tracker import ScaleBounds

    y, _, _ = window
    opt = dataclasses.replace(OptimizerConfig(), depth_scale_clamp=(0.9, 1.2))
    bounds = ScaleBounds.around(y.object_scale, y.hand_scale, opt)
    for start, end in ((3.0, 1.2), (0.1, 0.9), (1.05, 1.05)):
        clamped = bounds.apply(dataclasses.replace(y, depth_scale=jnp.asarray(start)))
        assert float(clamped.depth_scale) == pytest.approx(end)
        assert float(clamped.object_scale) == float(y.object_scale)  # inside its own range


def test_window_status_reads_the_history():
    from grag_jax.tracker import window_status

    assert window_status(np.array([3.0, 2.0, 2.5])) == "improved"
    assert window_status(np.array([3.0, 3.5, 4.0])) == "kept_initialisation"
    assert window_status(np.array([3.0, 2.0, np.nan])) == "diverged"


_OBJECT = ("object_rotation", "object_translation", "object_scale")
_HAND = ("hand_pose", "hand_orient", "hand_translation", "hand_scale")


def _held_and_free(window, term, switch, free_value, **fixed):
    """Value and gradient of ``term`` alone, with ``switch`` at ``free_value`` and not, at a
    point moved off the truth (object 2 cm along z and turned, hand moved 1 cm); ``fixed``
    sets other switches of the objective's config."""
    import dataclasses

    from grag_jax.objective import stage3_objective

    y, args, _ = window
    y = dataclasses.replace(
        y,
        object_translation=y.object_translation + jnp.asarray([0.0, 0.0, 0.02]),
        object_rotation=y.object_rotation + jnp.asarray([0.05, -0.03, 0.02]),
        hand_translation=y.hand_translation + jnp.asarray([0.01, 0.0, 0.0]),
    )
    alone = args.config.replace(**{f"use_{n}": n == term for n in TERM_NAMES}, **fixed)
    value_and_grad = jax.jit(jax.value_and_grad(stage3_objective))
    out, variant = {}, {}
    for held in (False, True):
        variant[held] = args.replace(config=alone.replace(**{switch: free_value != held}))
        value, grad = value_and_grad(y, variant[held])
        out[held] = (float(value), grad)
    free_value_at = lambda yy: float(value_and_grad(yy, variant[False])[0])
    return out[False], out[True], (y, free_value_at)


def _assert_same(g_a, g_b, names):
    for name in names:
        np.testing.assert_allclose(
            np.asarray(getattr(g_a, name)), np.asarray(getattr(g_b, name)), rtol=1e-9
        )


def test_depth_can_hold_the_rotation(window):
    """``depth_rotation=False`` (default): the depth term's value and its translation and
    scale gradients are the paper's form's; its medians' object-rotation gradient is zero (and
    not zero in the paper's form). The depth slope, which turns the object, is off here, and
    the coupling pulls the object as in the paper, so that the derivative is the value's."""
    (v_free, g_free), (v_held, g_held), (y, free_value_at) = _held_and_free(
        window, "depth", "depth_rotation", True, depth_slope=False, coupling_moves_object=True
    )
    assert v_free > 0 and v_held == pytest.approx(v_free, rel=1e-12)
    assert float(jnp.max(jnp.abs(g_free.object_rotation))) > 1e-6
    np.testing.assert_array_equal(np.asarray(g_held.object_rotation), 0.0)
    _assert_same(g_held, g_free, ("object_translation", "object_scale"))
    # The paper's form's rotation derivative against central differences (float64); the held
    # form's other derivatives are checked with the other terms in test_objective.py.
    import dataclasses

    direction = jnp.asarray([0.6, 0.2, -0.7])
    h = 1e-7
    moved = lambda s: dataclasses.replace(y, object_rotation=y.object_rotation + s * h * direction)
    fd = (free_value_at(moved(1.0)) - free_value_at(moved(-1.0))) / (2 * h)
    ad = float(jnp.sum(g_free.object_rotation * direction))
    np.testing.assert_allclose(ad, fd, rtol=1e-4, atol=1e-6)


def test_the_depth_slope_is_the_depth_terms_rotation_signal(window):
    """With the medians' rotation held (the default), the depth slope alone turns the object:
    without it the depth term's rotation gradient is 0, with it it is not; the slope only adds
    energy. Its rotation derivative inside the objective against central differences
    (float64), with the medians' rotation gradient on so that the value's whole change counts."""
    import dataclasses

    (v_on, g_on), (v_off, g_off), _ = _held_and_free(window, "depth", "depth_slope", True)
    assert v_on > v_off > 0
    np.testing.assert_array_equal(np.asarray(g_off.object_rotation), 0.0)
    assert float(jnp.max(jnp.abs(g_on.object_rotation))) > 1e-6
    (_, g_on), _, (y, on_value_at) = _held_and_free(
        window, "depth", "depth_slope", True, depth_rotation=True, coupling_moves_object=True
    )
    direction = jnp.asarray([[0.6, 0.2, -0.7], [-0.3, 0.5, 0.1], [0.2, -0.4, 0.6]])
    h = 1e-7
    moved = lambda s: dataclasses.replace(y, object_rotation=y.object_rotation + s * h * direction)
    fd = (on_value_at(moved(1.0)) - on_value_at(moved(-1.0))) / (2 * h)
    ad = float(jnp.sum(g_on.object_rotation * direction))
    np.testing.assert_allclose(ad, fd, rtol=1e-4, atol=1e-6)


def test_depth_can_hold_the_hand_pose(window):
    """``depth_articulation=False``: the depth term's value and its hand-translation gradient
    are unchanged; its articulation, orientation and scale gradients are zero (not zero by
    default)."""
    (v_free, g_free), (v_held, g_held), _ = _held_and_free(
        window, "depth", "depth_articulation", True
    )
    assert v_free > 0 and v_held == pytest.approx(v_free, rel=1e-12)
    assert float(jnp.max(jnp.abs(g_free.hand_pose))) > 1e-8
    for name in ("hand_pose", "hand_orient", "hand_scale"):
        np.testing.assert_array_equal(np.asarray(getattr(g_held, name)), 0.0)
    _assert_same(g_held, g_free, ("hand_translation", *_OBJECT))
    assert float(jnp.max(jnp.abs(g_held.hand_translation))) > 1e-8


def test_the_hand_alone_can_set_the_depth_scale(window):
    """``depth_scale_from_object=False``: the depth term's value and every gradient but the
    depth map scale's are unchanged, and that one no longer depends on where the object is
    (its residual, which the object's free size can fit at any scale, does not reach it);
    with ``True`` it does. The coupling is off, so the hand's residual is the scale's only
    other reading; the slope is on (it reads the scale too)."""
    import dataclasses

    from grag_jax.objective import stage3_objective

    (v_free, g_free), (v_held, g_held), _ = _held_and_free(
        window, "depth", "depth_scale_from_object", True
    )
    assert v_free > 0 and v_held == pytest.approx(v_free, rel=1e-12)
    _assert_same(g_held, g_free, _OBJECT + _HAND)
    assert float(g_held.depth_scale) != pytest.approx(float(g_free.depth_scale), rel=1e-3)
    y, args, _ = window
    alone = args.config.replace(
        **{f"use_{n}": n == "depth" for n in TERM_NAMES}, depth_coupling=False
    )
    grad = jax.jit(jax.grad(stage3_objective))
    scale_grad = {}
    for from_object in (True, False):
        a = args.replace(config=alone.replace(depth_scale_from_object=from_object))
        for dz in (0.0, 0.02):
            moved = dataclasses.replace(
                y,
                object_translation=y.object_translation + jnp.asarray([0.0, 0.0, dz]),
                hand_translation=y.hand_translation + jnp.asarray([0.0, 0.0, 0.01]),
            )
            scale_grad[from_object, dz] = float(grad(moved, a).depth_scale)
    assert abs(scale_grad[False, 0.0]) > 1e-3
    assert scale_grad[False, 0.02] == pytest.approx(scale_grad[False, 0.0], rel=1e-9)
    assert abs(scale_grad[True, 0.02] - scale_grad[True, 0.0]) > 0.1 * abs(scale_grad[True, 0.0])


def test_contact_can_hold_the_object(window):
    """``contact_moves_object=False`` (default): the contact term's value and its hand
    gradients are those of the paper's joint form; its object gradients are zero (and not
    zero in the joint form)."""
    (v_free, g_free), (v_held, g_held), (y, free_value_at) = _held_and_free(
        window, "contact", "contact_moves_object", True
    )
    assert v_free > 0 and v_held == pytest.approx(v_free, rel=1e-12)
    for name in _OBJECT:
        assert float(jnp.max(jnp.abs(getattr(g_free, name)))) > 1e-8, name
        np.testing.assert_array_equal(np.asarray(getattr(g_held, name)), 0.0)
    _assert_same(g_held, g_free, _HAND)
    assert float(jnp.max(jnp.abs(g_held.hand_translation))) > 1e-8
    # The joint form's object derivative against central differences (float64); the
    # held form's hand derivative is checked with the other terms in test_objective.py.
    import dataclasses

    direction = jnp.asarray([0.3, -0.5, 0.8])
    h = 1e-7
    moved = lambda s: dataclasses.replace(
        y, object_translation=y.object_translation + s * h * direction
    )
    fd = (free_value_at(moved(1.0)) - free_value_at(moved(-1.0))) / (2 * h)
    ad = float(jnp.sum(g_free.object_translation * direction))
    np.testing.assert_allclose(ad, fd, rtol=1e-4, atol=1e-6)


def test_depth_coupling_switch_leaves_out_only_the_contact_frames_coupling(window):
    """``depth_coupling=False`` is the depth term of a window without contact frames: equal
    to the coupled term with the flags zeroed, below the coupled term where the hand's and the
    object's depth errors differ (object 2 cm along z), and the same program in both forms."""
    import dataclasses

    from grag_jax.objective import stage3_objective

    y, args, _ = window
    y = dataclasses.replace(y, object_translation=y.object_translation + jnp.asarray([0, 0, 0.02]))
    alone = args.config.replace(**{f"use_{n}": n == "depth" for n in TERM_NAMES})
    no_flags = args.replace(
        data=dataclasses.replace(args.data, contact=jnp.zeros_like(args.data.contact))
    )
    value = jax.jit(stage3_objective)
    for mode in ("unbiased", "paper"):
        config = alone.replace(depth_mode=mode)
        coupled = float(value(y, args.replace(config=config)))
        uncoupled = float(value(y, args.replace(config=config.replace(depth_coupling=False))))
        flags_zeroed = float(value(y, no_flags.replace(config=config)))
        assert float(jnp.sum(args.data.contact)) > 0
        assert uncoupled == pytest.approx(flags_zeroed, rel=1e-12), mode
        assert coupled > uncoupled * (1 + 1e-3), mode


def test_depth_coupling_can_hold_the_object(window):
    """``coupling_moves_object=False`` (default), in both depth forms: the depth term's value
    and its hand gradients are those of the joint form; its object gradients are those of the
    uncoupled term (the coupling reaches the hand only), and differ in the joint form; both
    forms' object derivatives against central differences."""
    import dataclasses

    for mode in ("unbiased", "paper"):
        (v_free, g_free), (v_held, g_held), (y, free_value_at) = _held_and_free(
            window, "depth", "coupling_moves_object", True, depth_mode=mode, depth_slope=False
        )
        (_, g_uncoupled), _, (_, uncoupled_value_at) = _held_and_free(
            window, "depth", "depth_coupling", False, depth_mode=mode, depth_slope=False
        )
        assert v_free > 0 and v_held == pytest.approx(v_free, rel=1e-12), mode
        _assert_same(g_held, g_free, _HAND)
        _assert_same(g_held, g_uncoupled, ("object_translation", "object_scale"))
        coupled_part = jnp.abs(g_free.object_translation - g_held.object_translation)
        assert float(jnp.max(coupled_part)) > 1e-6, mode
        # The object derivatives against central differences (float64): the joint form's of
        # its own value, the held form's of the uncoupled term's value.
        step = 1e-7 * jnp.asarray([0.3, -0.5, 0.8])
        for value_at, grad in ((free_value_at, g_free), (uncoupled_value_at, g_held)):
            values = [
                value_at(
                    dataclasses.replace(y, object_translation=y.object_translation + sign * step)
                )
                for sign in (1.0, -1.0)
            ]
            fd = (values[0] - values[1]) / (2 * 1e-7)
            ad = float(jnp.sum(grad.object_translation * step)) / 1e-7
            np.testing.assert_allclose(ad, fd, rtol=1e-4, atol=1e-6, err_msg=mode)


def _tilted_patch(rng, n=300, tilt=(0.3, -0.1), offset=0.0, noise=0.0, dtype=jnp.float64):
    """Points of a patch 0.9 m away whose depth map is flat while the rendered points are
    tilted by ``tilt`` (dz/dx, dz/dy) and offset along the ray by ``offset`` metres."""
    xy = rng.uniform(-0.06, 0.06, size=(n, 2))
    d = 0.9 + noise * rng.normal(size=n)
    z = 0.9 + offset + xy @ np.asarray(tilt)
    return jnp.asarray(z, dtype), jnp.asarray(d, dtype), jnp.asarray(xy, dtype)


def test_depth_slope_measures_the_tilt_and_ignores_an_offset():
    from grag_jax.objective._depth import depth_slope_energy

    rng = np.random.default_rng(3)
    z, d, xy = _tilted_patch(rng)
    visible = jnp.ones(z.shape, bool)
    # The plane explains all of the residual: the energy is the variance of b . x.
    expected = float(np.var(np.asarray(xy) @ np.asarray([0.3, -0.1])))
    got = float(depth_slope_energy(z, d, visible, xy))
    assert got == pytest.approx(expected, rel=1e-3)
    # A depth offset of the whole shape (a segment's monocular depth error) costs nothing,
    # and neither does the true tilt: only the slope against the map counts.
    z0, d0, _ = _tilted_patch(rng, tilt=(0.0, 0.0), offset=0.04)
    assert float(depth_slope_energy(z0, d0, visible, xy)) < 1e-12
    assert float(depth_slope_energy(z, z + 0.03, visible, xy)) < 1e-12
    # A background pixel (1 m deeper) moves the estimate by its clipped share only.
    d_bad = d.at[0].set(1.9)
    assert float(depth_slope_energy(z, d_bad, visible, xy)) == pytest.approx(expected, rel=0.05)
    # Invalid depth (0) and invisible points are left out.
    half = jnp.arange(z.shape[0]) % 2 == 0
    d_holes = jnp.where(half, d, 0.0)
    a = depth_slope_energy(z, d_holes, visible, xy)
    b = depth_slope_energy(z, d, half, xy)
    np.testing.assert_allclose(float(a), float(b), rtol=1e-12)


def test_one_median_search_serves_the_slope_and_the_depth_term():
    # The objective finds the object's residual median once and hands its indices to both
    # terms: values and derivatives equal those of each term searching on its own.
    from grag_jax.objective._depth import depth_slope_energy, median_indices

    rng = np.random.default_rng(5)
    z, d, xy = _tilted_patch(rng, n=81, noise=0.003)
    d = d.at[::9].set(0.0)  # holes
    visible = jnp.asarray(rng.uniform(size=81) > 0.25)
    zh, dh = jnp.asarray(0.85 + 0.01 * rng.normal(size=40)), jnp.asarray(0.86 + 0.0 * z[:40])
    seen_h = jnp.ones(40, bool)

    def both(z_, s_, shared):
        idx = median_indices(z_ - s_ * d, visible & (d > 0)) if shared else None
        slope = depth_slope_energy(z_, d, visible, xy, s_, 0.05, median=idx)
        depth = depth_residual_frame_loss(
            z_, d, visible, zh, dh, seen_h, 1.0, depth_scale=s_, object_median=idx
        )
        return slope + depth

    # float64 finite differences of the shared form
    check_grads(lambda z_, s_: both(z_, s_, True), (z, 1.02), order=1, modes=("rev",), eps=1e-7)
    for s_ in (1.0, 1.03):
        np.testing.assert_allclose(float(both(z, s_, True)), float(both(z, s_, False)), rtol=1e-14)
        g_shared = jax.grad(both, argnums=(0, 1))(z, s_, True)
        g_alone = jax.grad(both, argnums=(0, 1))(z, s_, False)
        for a, b in zip(g_shared, g_alone, strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-15)
    # nothing selected: the indices are some valid ones, the terms 0 and finite
    none = jnp.zeros(81, bool)
    idx = median_indices(z - d, none)
    assert np.all((np.asarray(idx) >= 0) & (np.asarray(idx) < 81))
    assert float(depth_slope_energy(z, d, none, xy, median=idx)) == 0.0


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_depth_slope_gradients_jit_vmap_and_singular_inputs(dtype):
    from grag_jax.objective._depth import depth_slope_energy

    rng = np.random.default_rng(4)
    z, d, xy = _tilted_patch(rng, n=60, noise=0.002, dtype=dtype)
    visible = jnp.asarray(rng.uniform(size=60) > 0.2)
    f = lambda z_, s_: depth_slope_energy(z_, d, visible, xy, s_, 0.05)
    eps, rtol, atol = (1e-3, 3e-2, 1e-6) if dtype == jnp.float32 else (1e-7, 1e-5, 1e-12)
    check_grads(
        f, (z, jnp.asarray(1.01, dtype)), order=1, modes=("rev",), eps=eps, rtol=rtol, atol=atol
    )
    # jit equals eager; vmap over frames equals the loop.
    np.testing.assert_allclose(float(jax.jit(f)(z, 1.0)), float(f(z, 1.0)), rtol=1e-5)
    zs = jnp.stack([z, z + 0.01 * jnp.asarray(xy[:, 0]), z[::-1]])
    batched = jax.vmap(lambda zz: depth_slope_energy(zz, d, visible, xy))(zs)
    for row, zz in zip(batched, zs, strict=True):
        np.testing.assert_allclose(
            float(row), float(depth_slope_energy(zz, d, visible, xy)), rtol=1e-5, atol=1e-12
        )
    # Singular inputs: no point, too few, all on one line, all at one place: finite values
    # and gradients (0 below the point count).
    line = jnp.stack([jnp.linspace(-0.05, 0.05, 60), jnp.zeros(60)], -1).astype(dtype)
    same = jnp.zeros((60, 2), dtype)
    few = jnp.arange(60) < 5
    cases = [
        (jnp.zeros(60, bool), xy),
        (few, xy),
        (jnp.ones(60, bool), line),
        (jnp.ones(60, bool), same),
    ]
    for vis, lat in cases:
        energy = lambda zz, vis=vis, lat=lat: depth_slope_energy(zz, d, vis, lat)
        value, grad = jax.value_and_grad(energy)(z)
        assert np.isfinite(float(value)) and np.all(np.isfinite(np.asarray(grad)))
    assert float(depth_slope_energy(z, d, few, xy)) == 0.0
