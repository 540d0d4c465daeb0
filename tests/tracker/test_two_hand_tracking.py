"""The tracker tracks both hands of a two-hand folder (``window.hands = "all"``): two-hand
windows, the other hand carried, averaged, checkpointed and written as a two-hand result."""

import jax
import numpy as np
import pytest
from test_two_hand_folders import TINY, folders  # noqa: F401 (the folders fixture)

from grag_jax import formats
from grag_jax.config import load_config
from grag_jax.evaluation import evaluate_hands, load_hand_results
from grag_jax.tracker import SequenceTracker, track_sequence, write_result

ALL = load_config(overrides=[*TINY, 'window.hands="all"'])
HAND_SIDE = load_config(overrides=[*TINY, 'window.hands="hand_side"'])


def _initial(seq):
    reader = formats.open_sequence(seq)
    return {side: reader.hand_view(side).init() for side in reader.hands}


def _check_two_hand(result, seq):
    """Both hands tracked: finite, sharing the object, each moved from its initialisation."""
    assert sorted(result.hand_results) == ["left", "right"]
    assert result.hand_results["right"] is result.state  # the folder's hand_side
    init = _initial(seq)
    for side, state in result.hand_results.items():
        for key in ("hand_pose", "hand_global_orient", "hand_transl", "joints3d"):
            assert np.all(np.isfinite(getattr(state, key))), (side, key)
        np.testing.assert_array_equal(state.object_t, result.state.object_t)
        moved = np.abs(state.hand_transl - init[side].hand_transl).max()
        assert moved > 1e-6, side
    # The left hand was posed by the left model: its joints differ from the right model's.
    left = result.hand_results["left"]
    assert not np.allclose(left.joints3d, result.state.joints3d)


def _same(a, b):
    for side in a.hand_results:
        for key in ("object_R", "object_t", "hand_pose", "hand_global_orient", "hand_transl"):
            np.testing.assert_array_equal(
                getattr(a.hand_results[side], key), getattr(b.hand_results[side], key)
            )
        assert a.hand_results[side].hand_scale == b.hand_results[side].hand_scale


@pytest.mark.parametrize(
    "mode",
    [
        # The sequential two-hand window program compiles for about a minute on two cores
        # (85 s in all): left to `pytest -m slow` to keep `make test` under 15 minutes.
        pytest.param("sequential", marks=pytest.mark.slow),
        "parallel",
    ],
)
def test_both_hands_are_tracked_scored_and_resumed(folders, mode, tmp_path):  # noqa: F811
    seq = folders["two"]
    kwargs = dict(mode=mode, parallel_chunk=1)
    full = track_sequence(seq, tmp_path / "full", ALL, **kwargs)
    _check_two_hand(full, seq)
    # Interrupted after the first window and resumed from its checkpoint: the same result
    # (sequential: window 1 warm-starts both hands from window 0's stored shared frame).
    assert track_sequence(seq, tmp_path / "cut", ALL, stop_after=1, **kwargs) is None
    stored = np.load(tmp_path / "cut" / "checkpoints" / "window_00000.npz")
    assert stored["other_hand_pose"].shape == (8, 45)
    _same(full, track_sequence(seq, tmp_path / "cut", ALL, **kwargs))

    write_result(tmp_path / "full", full, ALL)
    results = load_hand_results(tmp_path / "full")
    assert sorted(results) == ["left", "right"]
    for side in results:
        np.testing.assert_allclose(results[side].joints3d, full.hand_results[side].joints3d)
    summary = formats.read_json(tmp_path / "full" / formats.SUMMARY_FILE)
    assert summary["hands"] == ["left", "right"]
    scores = evaluate_hands(results, seq, icp_random_starts=0)
    assert np.isfinite(scores["mrrpe_hands_mm"])
    for side in ("left", "right"):
        assert np.isfinite(scores["per_hand"][side]["mpjpe_mm"]), side


def test_two_hand_windows_add_the_other_hand_and_nothing_else(folders):  # noqa: F811
    import equinox as eqx

    seq = folders["two"]
    tasks = {}
    for name, config in (("all", ALL), ("hand_side", HAND_SIDE)):
        tracker = SequenceTracker(seq, None, config, mode="parallel")
        try:
            tasks[name] = [tracker.task(k, from_init=True) for k in range(tracker.num_windows)]
        finally:
            tracker.close()
    left = formats.open_sequence(seq).hand_view("left")
    init = left.init()
    for k, (two, one) in enumerate(zip(tasks["all"], tasks["hand_side"], strict=True)):
        assert one.y0.other_hand is None and one.data.other_hand is None
        other, data = two.y0.other_hand, two.data.other_hand
        sl = slice(7 * k, min(7 * k + 8, left.num_frames))
        t = sl.stop - sl.start
        np.testing.assert_allclose(np.asarray(other.translation)[:t], init.hand_transl[sl])
        np.testing.assert_allclose(np.asarray(data.orient_ref)[:t], init.hand_global_orient[sl])
        np.testing.assert_allclose(np.asarray(data.joints2d)[:t], left.joints2d[sl])
        np.testing.assert_allclose(np.asarray(data.joints2d_conf)[:t], left.joints2d_conf[sl])
        assert np.asarray(data.mask_pixels)[:t].sum() > 0
        np.testing.assert_allclose(np.asarray(two.other_hand_betas), init.hand_betas)
        low, high = (float(b) for b in two.bounds.other_hand)
        assert low < float(other.scale) < high
        # Without the other hand's leaves the window is the hand_side window.
        stripped = eqx.tree_at(
            lambda w: (w.y0.other_hand, w.data.other_hand, w.other_hand_betas, w.bounds.other_hand),
            two,
            (None, None, None, None),
            is_leaf=lambda x: x is None,
        )
        leaves_two, tree_two = jax.tree_util.tree_flatten(stripped)
        leaves_one, tree_one = jax.tree_util.tree_flatten(one)
        assert tree_two == tree_one
        for a, b in zip(leaves_two, leaves_one, strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-5)


def test_hand_side_and_single_hand_folders_model_one_hand(folders):  # noqa: F811
    # "hand_side" on a two-hand folder, and either value on a single-hand folder: the
    # windows model one hand, and a single-hand folder's windows are the same either way
    # (the solve gets the same inputs and no second hand: the same program).
    tasks = {}
    for name, seq, config in (
        ("two", folders["two"], HAND_SIDE),
        ("all", folders["single"], ALL),
        ("hand_side", folders["single"], HAND_SIDE),
    ):
        tracker = SequenceTracker(seq, None, config, mode="sequential")
        try:
            assert tracker.other_side is None and tracker.models.other_hand is None
            tasks[name] = [tracker.task(k) for k in range(tracker.num_windows)]
        finally:
            tracker.close()
    assert all(t.y0.other_hand is None and t.other_hand_betas is None for t in tasks["two"])
    for a, b in zip(tasks["all"], tasks["hand_side"], strict=True):
        leaves_a, tree_a = jax.tree_util.tree_flatten(a)
        leaves_b, tree_b = jax.tree_util.tree_flatten(b)
        assert tree_a == tree_b
        for x, y in zip(leaves_a, leaves_b, strict=True):
            # Up to the last bit of float32 distance transforms, which differ by that between
            # two reads of the same folder too (test_two_hand_folders).
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=0, atol=1e-5)


def test_a_frame_without_the_other_hand_is_masked_out(folders, tmp_path):  # noqa: F811
    # Frame 3 loses the left hand (no mask pixel, no detected joint): its window marks the
    # hand absent there and present elsewhere.
    import shutil

    from grag_jax.formats import write_png

    seq = shutil.copytree(folders["two"], tmp_path / "seq")
    reader = formats.open_sequence(seq)
    write_png(seq / "masks" / "hand_left" / "000003.png", np.zeros((48, 64), np.uint8))
    joints = dict(np.load(seq / "joints2d.npz"))
    joints["left_conf"][3] = 0.0
    np.savez(seq / "joints2d.npz", **joints)
    assert reader.num_frames == 9
    tracker = SequenceTracker(seq, None, ALL, mode="parallel")
    try:
        present = np.asarray(tracker.task(0, from_init=True).data.other_hand.present)
    finally:
        tracker.close()
    np.testing.assert_array_equal(present, np.arange(8) != 3)
