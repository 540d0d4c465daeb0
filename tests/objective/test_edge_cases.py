"""Finite values and gradients in degenerate situations."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from objective_synth import make_window, objective_grad, objective_terms


@pytest.fixture(scope="module")
def window():
    return make_window(num_frames=3)


def _assert_finite(y, args):
    # the same compiled programs for every case (only data values change), shared with the
    # other objective tests
    value, terms = objective_terms(y, args)
    grads = objective_grad(y, args)
    assert np.isfinite(float(value)), terms
    for leaf in jax.tree.leaves(grads):
        assert np.all(np.isfinite(np.asarray(leaf)))
    return value, terms, grads


def _set(args, **fields):
    data = args.data
    for name, value in fields.items():
        data = eqx.tree_at(lambda d, n=name: getattr(d, n), data, value)
    return args.replace(data=data)


def test_fully_occluded_object(window):
    y, args, _ = window
    d = args.data
    occluded = _set(
        args,
        hand_sdt=jnp.full_like(d.hand_sdt, -5.0),
        occluder_mask=jnp.ones_like(d.occluder_mask),
        object_sdt=jnp.zeros_like(d.object_sdt),
        mask_pixels=d.mask_pixels.at[:, 0].set(0.0),
        depth_valid=d.depth_valid.at[:, 0].set(False),
    )
    _, terms, _ = _assert_finite(y, occluded)
    assert float(terms["sog"]) == 0.0  # every object Gaussian is gated out


def test_a_hand_the_window_does_not_track_hides_the_object(window):
    # A two-hand sequence's other hand covering the whole image (its mask in occluder_mask,
    # the tracked hand's own mask unchanged): the object is hidden from the image terms as
    # under the tracked hand, and the hand's own terms are as before.
    y, args, _ = window
    d = args.data
    _, before, _ = _assert_finite(y, args)
    covered = _set(args, occluder_mask=jnp.ones_like(d.occluder_mask))
    _, terms, _ = _assert_finite(y, covered)
    assert float(before["sog"]) < 0.0
    assert float(terms["sog"]) == 0.0
    assert float(terms["joints2d"]) == float(before["joints2d"])


def test_empty_object_mask_and_no_image_gaussians(window):
    y, args, _ = window
    d = args.data
    sog = eqx.tree_at(lambda s: s.valid, d.image_sog, jnp.zeros_like(d.image_sog.valid))
    empty = _set(
        args,
        image_sog=sog,
        object_sdt=jnp.zeros_like(d.object_sdt),
        mask_pixels=d.mask_pixels.at[:, 0].set(0.0),
        depth_valid=d.depth_valid.at[:, 0].set(False),
    )
    _, terms, _ = _assert_finite(y, empty)
    assert float(terms["sog"]) == 0.0


def test_empty_hand_mask(window):
    y, args, _ = window
    d = args.data
    no_hand = _set(
        args,
        hand_sdt=jnp.zeros_like(d.hand_sdt),
        occluder_mask=jnp.zeros_like(d.occluder_mask),
        mask_pixels=d.mask_pixels.at[:, 1].set(0.0),
        depth_valid=d.depth_valid.at[:, 1].set(False),
        joints2d_conf=jnp.zeros_like(d.joints2d_conf),
    )
    _, terms, _ = _assert_finite(y, no_hand)
    assert float(terms["joints2d"]) == 0.0


def test_gaussians_behind_the_camera(window):
    y, args, _ = window
    # the box is 8 cm wide: at z = 1 cm part of it is behind the camera
    near = eqx.tree_at(lambda v: v.object_translation, y, y.object_translation.at[:, 2].set(0.01))
    _assert_finite(near, args)
    behind = eqx.tree_at(lambda v: v.object_translation, y, y.object_translation.at[:, 2].set(-0.5))
    _, terms, _ = _assert_finite(behind, args)
    assert float(terms["sog"]) == 0.0


def test_object_partly_outside_the_image(window):
    y, args, _ = window
    shifted = eqx.tree_at(
        lambda v: v.object_translation, y, y.object_translation.at[:, 0].add(0.13)
    )
    _, terms, grads = _assert_finite(shifted, args)
    assert float(jnp.abs(grads.object_translation).sum()) > 0


def test_zero_rotation_everywhere(window):
    y, args, _ = window
    t = y.object_rotation.shape[0]
    flat = _set(
        args,
        object_rotation_ref=jnp.broadcast_to(jnp.eye(3), (t, 3, 3)),
        hand_orient_ref=jnp.zeros((t, 3)),
    )
    zero = eqx.tree_at(lambda v: v.hand_pose, y, jnp.zeros_like(y.hand_pose))
    _assert_finite(zero, flat)


def test_padded_window_ignores_invalid_frames(window):
    y, args, _ = window
    padded = _set(args, valid=args.data.valid.at[2].set(False))
    _, v_full = objective_terms(y, padded)
    g = objective_grad(y, padded)
    assert np.all(np.asarray(g.hand_pose[2]) == 0) and np.all(np.asarray(g.object_rotation[2]) == 0)
    assert all(np.isfinite(float(v)) for v in v_full.values())


def test_preprocessing_marks_both_hands_as_occluders(window):
    from grag_jax.objective import preprocess_window

    _, args, frames = window
    d = args.data
    np.testing.assert_array_equal(np.asarray(d.occluder_mask), frames["hand_mask"])
    other = np.zeros_like(frames["hand_mask"])
    other[:, :10, :12] = True
    refs = (np.asarray(d.object_rotation_ref), np.asarray(d.hand_orient_ref))
    two = preprocess_window(
        {**frames, "other_hand_mask": other}, *refs, max_image_gaussians=256, num_neighbours=32
    )
    np.testing.assert_array_equal(np.asarray(two.occluder_mask), frames["hand_mask"] | other)
    # The tracked hand's own data are unchanged by the other hand.
    np.testing.assert_array_equal(np.asarray(two.hand_sdt), np.asarray(d.hand_sdt))
    with pytest.raises(ValueError, match="other_hand_mask must be"):
        preprocess_window({**frames, "other_hand_mask": other[:, :5]}, *refs)
