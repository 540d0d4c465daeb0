"""The Stage 3 objective of a two-hand window: each hand's terms, hand-hand penetration, a
missing hand masked, and the single-hand program unchanged."""

import dataclasses

import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest
from objective_synth import (
    add_other_hand,
    eqx_replace,
    fd_check,
    make_window,
    objective_grad,
    objective_terms,
    objective_value,
)

from grag_jax.hand import default_hand, hand_capsules, hand_forward
from grag_jax.objective import (
    TERM_NAMES,
    LossWeights,
    stage3_objective,
    stage3_objective_with_terms,
)
from grag_jax.objective._objective import hand_hand_penetration
from grag_jax.runtime import count_traces

_ravel = lambda t: jax.flatten_util.ravel_pytree(t)[0]


@pytest.fixture(scope="module")
def windows():
    """The two-hand window ``(y, args)`` and the single-hand window of the same frames."""
    y, args, _, single = add_other_hand(make_window(num_frames=3))
    return (y, args), single


def _only(weights: LossWeights, name: str) -> LossWeights:
    """Weights with every data term but ``name`` off (as the term breakdown's derivative)."""
    off = dict(sog=0.0, silhouette=0.0, depth=0.0, joints2d=0.0, contact=0.0, smoothness=0.0)
    keep = {name: getattr(weights, name)}
    return dataclasses.replace(weights, **(off | keep))


def _strip(y, args):
    """The two-hand window with its second hand removed (the single-hand structure)."""
    data = eqx_replace(args.data, other_hand=None)
    return eqx_replace(y, other_hand=None), args.replace(data=data, other_hand_model=None)


def _missing(args):
    """The same window with the second hand absent from every frame (same shapes)."""
    present = jnp.zeros_like(args.data.other_hand.present)
    return eqx.tree_at(lambda a: a.data.other_hand.present, args, present)


def _moved(y, shift):
    other = y.other_hand
    moved = eqx_replace(other, translation=other.translation + jnp.asarray(shift))
    return eqx_replace(y, other_hand=moved)


def test_single_hand_window_is_todays(windows):
    """Without a second hand the window is the single-hand one: the preprocessing of the
    tracked hand's arrays does not change with the other hand's fields, and the objective's
    value and gradient of the stripped window are those of the single-hand window."""
    (y, args), (ys, args_s) = windows
    assert args_s.data.other_hand is None and ys.other_hand is None
    stripped_y, stripped = _strip(y, args)
    for a, b in zip(jax.tree.leaves(stripped.data), jax.tree.leaves(args_s.data), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    v1, t1 = objective_terms(stripped_y, stripped)
    v0, t0 = objective_terms(ys, args_s)
    assert float(v1) == float(v0)
    assert all(float(t1[n]) == float(t0[n]) for n in TERM_NAMES)
    np.testing.assert_array_equal(
        _ravel(objective_grad(stripped_y, stripped)), _ravel(objective_grad(ys, args_s))
    )
    # The second hand adds its own terms (and the hand-hand penetration) only when present.
    v2, t2 = objective_terms(y, args)
    assert float(t2["joints2d"]) < 1e-20 and float(t2["contact"]) > float(t0["contact"])


def test_two_hands_at_their_truth(windows):
    """Each per-hand term of the second hand is near its optimum at the truth as the tracked
    hand's is, moving the second hand raises the objective, and the second hand's data leave
    the tracked hand's 2D-joint gradient alone."""
    (y, args), (ys, args_s) = windows
    _, t2 = objective_terms(y, args)
    _, t1 = objective_terms(ys, args_s)
    for name in ("silhouette", "depth", "contact"):
        # The second hand's share (two-hand minus single-hand) is of the tracked hand's size.
        share = float(t2[name]) - float(t1[name])
        assert 0 <= share < 3.0 * float(t1[name]) + 1e-9, name
    assert float(t2["joints2d"]) < 1e-20
    rng = np.random.default_rng(0)
    shaken = eqx_replace(
        y.other_hand,
        pose=y.other_hand.pose + jnp.asarray(rng.normal(size=(3, 45)) * 0.1),
        translation=y.other_hand.translation + jnp.asarray(rng.normal(size=(3, 3)) * 0.005),
    )
    yp = eqx_replace(y, other_hand=shaken)
    only = args.replace(weights=_only(args.weights, "joints2d"))
    g_truth = np.linalg.norm(_ravel(objective_grad(y, only).other_hand.pose))
    assert g_truth < 1e-6 * np.linalg.norm(_ravel(objective_grad(yp, only).other_hand.pose))
    # The silhouette of a rasterised mask is near, not at, its optimum: as the tracked hand's.
    only = args.replace(weights=_only(args.weights, "silhouette"))
    g = objective_grad(y, only)
    g_other, g_main = np.linalg.norm(g.other_hand.pose), np.linalg.norm(g.hand_pose)
    assert (
        g_other < 3.0 * g_main
        and g_other < np.linalg.norm(objective_grad(yp, only).other_hand.pose) * 3.0
    )
    # The synthetic grasp's fingers dip into the box for both hands (contact is not at its
    # optimum there), and the depth map holds the hand's median vertex depth, behind its
    # visible surface (so a hand moved away from the camera fits it better, both hands
    # alike): the image terms place the hand across the image and towards the camera.
    no_contact = args.replace(weights=dataclasses.replace(args.weights, contact=0.0))
    base = float(objective_value(y, no_contact))
    for shift in ((0.01, 0.0, 0.0), (0.0, -0.01, 0.0), (0.0, 0.0, -0.02)):
        assert float(objective_value(_moved(y, shift), no_contact)) > base, shift
    # The tracked hand's articulation gradient from its joints is the single-hand window's.
    only = args.replace(weights=_only(args.weights, "joints2d"))
    only_s = args_s.replace(weights=_only(args_s.weights, "joints2d"))
    y_main = eqx_replace(yp, hand_pose=yp.hand_pose + 0.05)
    ys_main = eqx_replace(ys, hand_pose=ys.hand_pose + 0.05)
    np.testing.assert_allclose(
        np.asarray(objective_grad(y_main, only).hand_pose),
        np.asarray(objective_grad(ys_main, only_s).hand_pose),
        rtol=1e-12,
        atol=1e-15,
    )


def test_missing_hand_is_masked_in_the_same_program(windows):
    """A second hand absent from every frame adds nothing (value exactly the single-hand
    window's of the same data) and takes no gradient, in the program compiled for it present,
    whatever its variables hold."""
    (y, args), _ = windows
    objective_terms(y, args)
    objective_grad(y, args)
    missing = _missing(args)
    far = _moved(y, (0.3, -0.2, -0.4))  # even at the camera centre
    with count_traces() as traces:
        v, terms = objective_terms(far, missing)
        g = objective_grad(far, missing)
    assert not traces, dict(traces)
    stripped_y, stripped = _strip(y, missing)
    v0, t0 = objective_terms(stripped_y, stripped)
    assert float(v) == float(v0)
    assert all(float(terms[n]) == float(t0[n]) for n in TERM_NAMES)
    g0 = objective_grad(stripped_y, stripped)
    assert np.all(np.asarray(_ravel(g.other_hand)) == 0.0)
    np.testing.assert_allclose(_ravel(eqx_replace(g, other_hand=None)), _ravel(g0), rtol=1e-12)
    # One frame missing: only that frame's second-hand entries lose their gradient.
    one = eqx.tree_at(lambda a: a.data.other_hand.present, args, jnp.asarray([True, False, True]))
    with count_traces() as traces:
        g1 = objective_grad(y, one).other_hand
    assert not traces
    assert np.all(np.asarray(g1.pose[1]) == 0) and np.all(np.asarray(g1.translation[1]) == 0)
    assert np.linalg.norm(np.asarray(g1.translation[0])) > 0


_RIGHT, _LEFT = default_hand("right"), default_hand("left")


def _pair_penetration(shift):
    """Hand-hand penetration of a right hand at the origin and a left one at ``shift``."""

    def posed(model, translation):
        zeros = jnp.zeros(45, shift.dtype)
        out = hand_forward(model, jnp.zeros(10, shift.dtype), zeros, zeros[:3], translation)
        return out, hand_capsules(model, out)

    a, caps_a = posed(_RIGHT, jnp.zeros(3, shift.dtype))
    b, caps_b = posed(_LEFT, shift)
    return hand_hand_penetration(a.vertices, caps_a, b.vertices, caps_b)


def test_hand_hand_penetration():
    """Zero for separated hands, positive with a separating descent direction when they
    overlap, finite with a finite gradient where they coincide, and FD-checked."""
    value = jax.jit(_pair_penetration)
    grad = jax.jit(jax.grad(_pair_penetration))
    assert float(value(jnp.asarray([0.0, 0.0, 0.3]))) == 0.0
    assert np.all(np.asarray(grad(jnp.asarray([0.0, 0.0, 0.3]))) == 0.0)
    overlap = jnp.asarray([0.0, 0.0, 0.01])
    assert float(value(overlap)) > 0
    g = np.asarray(grad(overlap))
    stepped = overlap - 1e-3 * jnp.asarray(g) / np.linalg.norm(g)
    assert float(value(stepped)) < float(value(overlap))
    # Following the descent direction separates the hands.
    shift = overlap
    for _ in range(60):
        g = grad(shift)
        shift = shift - 2e-3 * g / jnp.maximum(jnp.linalg.norm(g), 1e-30)
    assert float(value(shift)) < 1e-3 * float(value(overlap))
    for touching in (jnp.zeros(3), jnp.asarray([0.0, 0.0, 1e-9])):
        assert np.isfinite(float(value(touching)))
        assert np.all(np.isfinite(np.asarray(grad(touching))))
    fd_check(_pair_penetration, overlap, num_dirs=3, eps=1e-6, rtol=1e-5, atol=1e-9)
    # float32, the tracker's dtype: the gradient against float64 central differences.
    g32 = np.asarray(grad(overlap.astype(jnp.float32)), np.float64)
    for direction in np.random.default_rng(4).normal(size=(3, 3)):
        step = 1e-6 * direction / np.linalg.norm(direction)
        fd = (float(value(overlap + step)) - float(value(overlap - step))) / 2e-6
        np.testing.assert_allclose(g32 @ (step / 1e-6), fd, rtol=2e-2, atol=1e-6)


# The per-hand terms are the single-hand term functions, FD-checked in float64 and float32 in
# test_objective.py; the new hand-hand term is checked below and in test_hand_hand_penetration.
# This integration check of the whole two-hand objective compiles another configuration.
@pytest.mark.slow
def test_two_hand_objective_finite_differences(windows):
    """The two-hand objective's gradient against central differences (float64) along random
    directions, at a perturbed point, in the paper's forms of contact and depth (the defaults
    hold the object in the contact term and parts of the pose in the depth term, so their
    total's gradient is a partial one)."""
    (y, args), _ = windows
    config = args.config.replace(
        contact_moves_object=True, depth_rotation=True, depth_articulation=True
    )
    full = args.replace(config=config)
    rng = np.random.default_rng(3)
    noise = lambda a, s: a + jnp.asarray(rng.normal(size=a.shape) * s, a.dtype)
    other = y.other_hand
    yp = eqx_replace(
        y,
        hand_pose=noise(y.hand_pose, 0.05),
        other_hand=eqx_replace(
            other,
            pose=noise(other.pose, 0.05),
            orient=noise(other.orient, 0.03),
            translation=noise(other.translation, 0.003),
            scale=other.scale - 0.01,
        ),
    )
    pairs = fd_check(
        lambda v: stage3_objective(v, full),
        yp,
        num_dirs=3,
        eps=1e-7,
        rtol=2e-4,
        atol=1e-5,
        max_tries=12,
    )
    assert any(abs(ad) > 1e-3 for ad, _ in pairs)


@pytest.mark.slow  # another full compile, in float32 (the terms' float32 checks: above)
def test_two_hand_gradient_in_float32(windows):
    """The float32 gradient (the tracker's dtype) of the two-hand objective against the
    float64 one along random directions (looser tolerance, as the single-hand test)."""
    (y, args), _ = windows
    to32 = lambda t: jax.tree.map(
        lambda a: a.astype(jnp.float32) if eqx.is_array(a) and a.dtype == jnp.float64 else a, t
    )
    yp = _moved(y, (0.002, -0.001, 0.003))
    g64 = np.asarray(_ravel(objective_grad(yp, args)))
    g32 = np.asarray(_ravel(objective_grad(to32(yp), to32(args))), np.float64)
    assert np.all(np.isfinite(g32))
    directions = np.random.default_rng(1).normal(size=(4, g64.shape[0]))
    scale = np.linalg.norm(g64)
    np.testing.assert_allclose(directions @ g32, directions @ g64, atol=2e-2 * scale, rtol=0)


@pytest.mark.slow  # eager runs op by op
def test_two_hand_jit_equals_eager(windows):
    """Eager evaluation (op by op) equals the compiled program; the light switches keep the
    eager run short while the second hand's 2D joints and smoothness take part."""
    (y, args), _ = windows
    light = args.replace(
        config=args.config.replace(use_silhouette=False, use_depth=False, use_contact=False)
    )
    yp = _moved(y, (0.002, 0.0, -0.001))
    eager = stage3_objective_with_terms(yp, light)[1]
    jitted = jax.jit(stage3_objective_with_terms)(yp, light)[1]
    assert float(jitted["joints2d"]) > 0
    for name in TERM_NAMES:
        np.testing.assert_allclose(float(eager[name]), float(jitted[name]), rtol=1e-10)


@pytest.mark.slow  # one more full compile
def test_two_hand_vmap_over_windows_equals_loop(windows):
    (y, args), _ = windows
    yp = _moved(y, (0.003, 0.0, 0.0))
    missing = _missing(args)
    ys = jax.tree.map(lambda a, b: jnp.stack([a, b]), y, yp)
    datas = jax.tree.map(lambda a, b: jnp.stack([a, b]), args.data, missing.data)
    batched = jax.jit(jax.vmap(lambda yy, dd: stage3_objective(yy, args.replace(data=dd))))(
        ys, datas
    )
    np.testing.assert_allclose(
        np.asarray(batched),
        [float(objective_value(y, args)), float(objective_value(yp, missing))],
        rtol=1e-10,
    )
