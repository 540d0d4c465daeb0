"""A hand the images do not show keeps its input moved by the seen frames' correction."""

import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from grag_jax.config import load_config
from grag_jax.formats import write_example_sequence
from grag_jax.objective import HandData
from grag_jax.synth import hide_hand
from grag_jax.tracker import (
    SequenceTracker,
    hand_seen,
    hold_unseen_hands,
    seen_neighbours,
    track_sequence,
)

# The tracker tests' sizes (tests/tracker/test_tracker.py): the same compiled window solve.
OVERRIDES = [
    "window.steps=4",
    "sog.num_object_gaussians=64",
    "sog.max_image_gaussians=64",
    "sog.num_neighbours=8",
]
#: Frames of the 17-frame test sequence in which the hand has left the picture.
GONE = [12, 13, 14, 15, 16]


def test_seen_neighbours_interpolate_between_and_hold_at_the_ends():
    seen = jnp.array([0, 1, 1, 0, 0, 0, 1, 0, 0], bool)
    before, after, w = seen_neighbours(seen)
    np.testing.assert_array_equal(before, [1, 1, 2, 2, 2, 2, 6, 6, 6])
    np.testing.assert_array_equal(after, [1, 1, 2, 6, 6, 6, 6, 6, 6])
    np.testing.assert_allclose(w, [0, 0, 0, 0.25, 0.5, 0.75, 0, 0, 0])
    # No seen frame: every frame is its own; all seen: the same.
    for flags in (np.zeros(5, bool), np.ones(5, bool)):
        b, a, w = seen_neighbours(jnp.asarray(flags))
        np.testing.assert_array_equal(b, np.arange(5))
        np.testing.assert_array_equal(a, np.arange(5))
        np.testing.assert_array_equal(w, 0.0)


def test_a_joint_outside_the_image_is_not_evidence():
    joints = np.full((4, 21, 2), 10.0)
    conf = np.zeros((4, 21))
    pixels = np.array([0.0, 5.0, 0.0, 0.0])  # frame 1: mask pixels only
    conf[2, 3] = 0.9  # frame 2: one confident joint inside the image
    joints[3] = [70.0, 10.0]  # frame 3: confident joints, all right of a 64 px image
    conf[3] = 0.9
    seen = hand_seen(pixels, joints, conf, height=48, width=64)
    np.testing.assert_array_equal(seen, [False, True, True, False])
    # The data terms' rule (round(uv) a pixel): -0.5 is inside, width - 0.5 is not.
    joints[3, 0] = [-0.5, 47.4]
    assert bool(hand_seen(pixels, joints, conf, height=48, width=64)[3])


@pytest.fixture(scope="module")
def window(tmp_path_factory):
    """Window 0 (8 frames) of a tiny sequence: its data and starting variables."""
    seq = write_example_sequence(tmp_path_factory.mktemp("seq") / "s", num_frames=9, seed=3)
    tracker = SequenceTracker(seq, None, load_config(overrides=OVERRIDES))
    task = tracker.task(0)
    tracker.close()
    return task.data, task.y0


def _unseen(data, frames):
    """``data`` with no hand evidence in ``frames``."""
    gone = np.isin(np.arange(data.valid.shape[0]), frames)
    pixels = np.where(gone[:, None] & (np.arange(2) == 1), 0.0, np.asarray(data.mask_pixels))
    conf = np.where(gone[:, None], 0.0, np.asarray(data.joints2d_conf))
    return eqx.tree_at(
        lambda d: (d.mask_pixels, d.joints2d_conf),
        data,
        (jnp.asarray(pixels, data.mask_pixels.dtype), jnp.asarray(conf, data.joints2d_conf.dtype)),
    )


def _solved(y0, seed):
    """``y0`` moved by a different correction in every frame (a stand-in for a solve)."""
    rng = np.random.default_rng(seed)
    move = lambda a, s: a + jnp.asarray(rng.normal(size=a.shape) * s, a.dtype)
    return eqx.tree_at(
        lambda y: (y.hand_translation, y.hand_orient, y.hand_pose, y.object_translation),
        y0,
        (
            move(y0.hand_translation, 0.01),
            move(y0.hand_orient, 0.05),
            move(y0.hand_pose, 0.05),
            move(y0.object_translation, 0.01),
        ),
    )


def test_unseen_frames_take_the_seen_frames_correction(window):
    data, y0 = window
    data = _unseen(data, [2, 3, 6, 7])  # an occlusion (2-3) and an exit (6-7)
    data = eqx.tree_at(lambda d: d.frozen, data, jnp.zeros_like(data.frozen).at[0].set(True))
    solved = _solved(y0, 0)
    held = hold_unseen_hands(solved, y0, data)
    corr = np.asarray(solved.hand_translation - y0.hand_translation)
    got = np.asarray(held.hand_translation - y0.hand_translation)
    # Between seen frames 1 and 4: linear in time; after the last seen frame 5: its own.
    np.testing.assert_allclose(got[2], corr[1] + (corr[4] - corr[1]) / 3, rtol=1e-6)
    np.testing.assert_allclose(got[3], corr[1] + 2 * (corr[4] - corr[1]) / 3, rtol=1e-6)
    np.testing.assert_allclose(got[6:8], np.broadcast_to(corr[5], (2, 3)), rtol=1e-6)
    corr_o = np.asarray(solved.hand_orient - y0.hand_orient)
    np.testing.assert_allclose(np.asarray(held.hand_orient - y0.hand_orient)[7], corr_o[5])
    # The articulation keeps its starting values there; seen and frozen frames, the object
    # and the scales are as solved.
    np.testing.assert_array_equal(held.hand_pose[2:4], y0.hand_pose[2:4])
    np.testing.assert_array_equal(held.hand_pose[6:8], y0.hand_pose[6:8])
    for t in (0, 1, 4, 5):
        np.testing.assert_array_equal(held.hand_translation[t], solved.hand_translation[t])
        np.testing.assert_array_equal(held.hand_pose[t], solved.hand_pose[t])
    np.testing.assert_array_equal(held.object_translation, solved.object_translation)
    assert float(held.depth_scale) == float(solved.depth_scale)


def test_the_second_hand_is_held_by_its_own_evidence(window):
    # A two-hand window made of the tracked hand twice: the second one unseen in frames
    # 5-7 and missing in frame 1, the tracked one seen everywhere.
    data, y0 = window
    n = data.valid.shape[0]
    conf = np.asarray(data.joints2d_conf).copy()
    conf[5:] = 0.0
    pixels = np.asarray(data.mask_pixels[:, 1]).copy()
    pixels[5:] = 0.0
    other = HandData(
        hand_sdt=data.hand_sdt,
        mask_pixels=jnp.asarray(pixels, data.mask_pixels.dtype),
        depth_median=data.depth_median[:, 1],
        depth_valid=data.depth_valid[:, 1],
        joints2d=data.joints2d,
        joints2d_conf=jnp.asarray(conf, data.joints2d_conf.dtype),
        contact=data.contact,
        orient_ref=data.hand_orient_ref,
        present=jnp.ones(n, bool).at[1].set(False),
    )
    data2 = eqx.tree_at(lambda d: d.other_hand, data, other, is_leaf=lambda x: x is None)
    start = eqx.tree_at(lambda y: y.other_hand, y0, y0.main_hand, is_leaf=lambda x: x is None)
    solved = _solved(start, 4)
    solved = eqx.tree_at(
        lambda y: y.other_hand, solved, solved.main_hand, is_leaf=lambda x: x is None
    )
    held = hold_unseen_hands(solved, start, data2)
    np.testing.assert_array_equal(held.hand_translation, solved.hand_translation)
    corr = np.asarray(solved.other_hand.translation - start.other_hand.translation)
    got = np.asarray(held.other_hand.translation - start.other_hand.translation)
    np.testing.assert_allclose(got[5:], np.broadcast_to(corr[4], (n - 5, 3)), rtol=1e-12)
    # The missing frame is neither held nor a seen neighbour; the seen ones are as solved.
    np.testing.assert_array_equal(got[:5], corr[:5])
    np.testing.assert_array_equal(held.other_hand.pose[5:], start.other_hand.pose[5:])


def test_a_window_that_never_sees_the_hand_keeps_its_start(window):
    data, y0 = window
    data = _unseen(data, list(range(8)))
    held = hold_unseen_hands(_solved(y0, 1), y0, data)
    np.testing.assert_array_equal(held.hand_translation, y0.hand_translation)
    np.testing.assert_array_equal(held.hand_orient, y0.hand_orient)


def test_the_hold_is_the_same_jitted_and_batched(window):
    data, y0 = window
    data = _unseen(data, [0, 6, 7])
    solved = [_solved(y0, s) for s in (2, 3)]
    eager = [hold_unseen_hands(s, y0, data) for s in solved]
    jitted = jax.jit(hold_unseen_hands)(solved[0], y0, data)
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *solved)
    batched = jax.vmap(hold_unseen_hands, in_axes=(0, None, None))(stacked, y0, data)
    np.testing.assert_allclose(jitted.hand_translation, eager[0].hand_translation, rtol=1e-12)
    for i in range(2):
        np.testing.assert_allclose(
            batched.hand_translation[i], eager[i].hand_translation, rtol=1e-12
        )
        np.testing.assert_allclose(batched.hand_orient[i], eager[i].hand_orient, rtol=1e-12)


def test_a_hand_that_leaves_keeps_the_last_seen_correction(tmp_path):
    seq = write_example_sequence(tmp_path / "s", num_frames=17, width=64, height=48, seed=0)
    seq = hide_hand(seq, tmp_path / "gone", GONE)
    assert json.loads((seq / "hidden_hand.json").read_text()) == {"frames": GONE}
    result = track_sequence(seq, None, load_config(overrides=OVERRIDES))
    init = np.load(seq / "init.npz")
    correction = result.state.hand_transl - init["hand_transl"]
    last_seen = GONE[0] - 1
    # Sequential windows: the gone frames of window 7 take frame 11's correction, window 14
    # sees no hand and keeps its warm start, which carries the shared frame's correction.
    assert np.any(np.abs(correction[last_seen]) > 1e-6)
    np.testing.assert_allclose(
        correction[GONE], np.broadcast_to(correction[last_seen], (len(GONE), 3)), atol=1e-9
    )
    np.testing.assert_allclose(result.state.hand_pose[GONE], init["hand_pose"][GONE], atol=1e-9)
