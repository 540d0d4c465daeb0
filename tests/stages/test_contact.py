"""Contact flags from VLM intervals and from mask proximity."""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest
from scipy import ndimage

from grag_jax.stages import (
    ContactIntervalsError,
    binary_scores,
    contact_from_intervals,
    contact_from_masks,
    dilate_mask,
    filter_contact,
    load_contact_intervals,
    parse_contact_intervals,
)


def test_intervals_to_frames_at_fps():
    answer = {
        "timeline_reasoning": "reach, grasp, release, grasp again",
        "contact_intervals": [
            {"start_sec": 0.7, "end_sec": 1.2},
            {"start_sec": 2.05, "end_sec": 9},
        ],
        "no_contact_before_sec": 0.5,
    }
    flags = contact_from_intervals(answer, num_frames=25, fps=10.0)
    expected = np.zeros(25)
    expected[7:13] = 1.0  # 0.7 s .. 1.2 s inclusive
    expected[21:] = 1.0  # 2.1 s onwards (2.05 falls between frames)
    np.testing.assert_array_equal(flags, expected)
    # Same answer at 5 fps: frame t at t / 5 seconds.
    flags5 = contact_from_intervals(answer, num_frames=10, fps=5.0)
    np.testing.assert_array_equal(flags5, [0, 0, 0, 0, 1, 1, 1, 0, 0, 0])


def test_no_contact_before_overrides_intervals():
    flags = contact_from_intervals(
        {"contact_intervals": [{"start_sec": 0.0, "end_sec": 1.0}], "no_contact_before_sec": 0.45},
        num_frames=12,
        fps=10.0,
    )
    np.testing.assert_array_equal(np.nonzero(flags)[0], np.arange(5, 11))


def test_recorded_frame_times_are_used():
    # Frames resampled from a 30 fps video: their source timestamps, not t / fps, count.
    times = np.array([0.0, 0.1, 0.2333, 0.3333, 0.4333])
    flags = contact_from_intervals(
        {"contact_intervals": [{"start_sec": 0.2, "end_sec": 0.3}]}, frame_times=times
    )
    np.testing.assert_array_equal(flags, [0, 0, 1, 0, 0])


def test_fenced_json_answer_and_file(tmp_path):
    text = (
        'Step 1 ...\n```json\n{"timeline_reasoning": "x", "contact_intervals": [],'
        ' "no_contact_before_sec": 3.0}\n```\n'
    )
    parsed = parse_contact_intervals(text)
    assert parsed.intervals == () and parsed.no_contact_before_sec == 3.0
    path = tmp_path / "vlm.json"
    path.write_text(json.dumps({"contact_intervals": [{"start_sec": 1, "end_sec": 2}]}))
    loaded = load_contact_intervals(path)
    assert loaded.intervals == ((1.0, 2.0),) and loaded.no_contact_before_sec == 0.0
    assert np.all(contact_from_intervals(loaded, num_frames=5, fps=10.0) == 0)


@pytest.mark.parametrize(
    ("answer", "message"),
    [
        ({"no_contact_before_sec": 1.0}, "missing field 'contact_intervals'"),
        ({"contact_intervals": [{"start_sec": 2, "end_sec": 1}]}, "ends"),
        ({"contact_intervals": [{"start_sec": "a", "end_sec": 1}]}, "start_sec must be a number"),
        ({"contact_intervals": [{"start": 0, "end": 1}]}, "start_sec and end_sec"),
        ({"contact_intervals": [], "no_contact_before_sec": -1}, "no_contact_before_sec"),
        ("not json at all", "not valid JSON"),
    ],
)
def test_bad_answers_are_reported(answer, message):
    with pytest.raises(ContactIntervalsError, match=message):
        parse_contact_intervals(answer, source="vlm.json")


def test_dilation_matches_scipy():
    rng = np.random.default_rng(0)
    masks = rng.random((3, 17, 23)) > 0.93
    for k in (1, 3, 5):
        ours = np.asarray(dilate_mask(masks, k))
        structure = np.zeros((1, k, k), bool)
        structure[0] = True
        ref = ndimage.binary_dilation(masks, structure=structure)
        np.testing.assert_array_equal(ours, ref)
    with pytest.raises(ValueError, match="odd"):
        dilate_mask(masks, 4)


def _two_squares(gap: int, size: int = 32) -> tuple[np.ndarray, np.ndarray]:
    hand = np.zeros((size, size), bool)
    obj = np.zeros((size, size), bool)
    hand[8:20, 2:10] = True
    obj[8:20, 10 + gap : 20 + gap] = True
    return hand, obj


def test_mask_proximity_threshold_is_the_dilation():
    # With a k x k dilation of both masks, contact iff the Chebyshev gap between pixels is
    # at most k - 1, i.e. at most k - 2 background pixels between them.
    for k in (3, 5, 7):
        for gap in range(0, 8):
            hand, obj = _two_squares(gap)
            flag = float(contact_from_masks(hand, obj, kernel_size=k))
            assert flag == float(gap <= k - 2), (k, gap)


def test_mask_contact_batched_and_jit():
    frames = [_two_squares(g) for g in (0, 1, 2, 5)]
    hand = np.stack([f[0] for f in frames])
    obj = np.stack([f[1] for f in frames])
    flags = contact_from_masks(hand, obj)
    np.testing.assert_array_equal(np.asarray(flags), [1, 1, 0, 0])
    jitted = jax.jit(contact_from_masks, static_argnames=("kernel_size", "min_overlap_pixels"))
    np.testing.assert_array_equal(np.asarray(jitted(hand, obj, kernel_size=7)), [1, 1, 1, 1])
    # Touching squares overlap on 2 columns x 14 rows after dilation, a 1 px gap on 1 column.
    np.testing.assert_array_equal(
        np.asarray(contact_from_masks(hand, obj, min_overlap_pixels=28)), [1, 0, 0, 0]
    )
    np.testing.assert_array_equal(
        np.asarray(contact_from_masks(hand, obj, min_overlap_pixels=29)), [0, 0, 0, 0]
    )


def test_binary_scores():
    gt = np.array([1, 1, 1, 1, 0, 0, 1, 0])
    pred = np.array([1, 1, 0, 1, 1, 0, 1, 0])
    s = binary_scores(pred, gt)
    assert (s["tp"], s["fn"], s["fp"], s["tn"]) == (4, 1, 1, 2)
    assert s["precision"] == pytest.approx(0.8)
    assert s["recall"] == pytest.approx(0.8)
    assert s["f1"] == pytest.approx(0.8)
    assert s["balanced_accuracy"] == pytest.approx((0.8 + 2 / 3) / 2)
    # A predictor that always says "contact" has balanced accuracy 0.5 however skewed the data.
    always = binary_scores(np.ones(100), np.r_[np.ones(97), np.zeros(3)])
    assert always["accuracy"] == pytest.approx(0.97)
    assert always["balanced_accuracy"] == pytest.approx(0.5)


def _flags(text: str) -> np.ndarray:
    return np.array([int(c) for c in text], np.float32)


def test_contact_filter_removes_single_frame_flickers_and_keeps_runs():
    # A one-frame dropout inside the grasp and a one-frame false contact after the release
    # are removed; the grasp's run stays.
    noisy = _flags("0000000011111011111110001000")
    clean = _flags("0000000011111111111110000000")
    np.testing.assert_array_equal(filter_contact(noisy, 3), clean)
    # At the ends, a lone contact is removed (a false contact pulls a far hand onto the
    # object), a lone no-contact is kept (a release at the last frame stays a release).
    for given, expected in (
        ("1000", "0000"),
        ("0001", "0000"),
        ("1100", "1100"),
        ("0111", "0111"),
        ("1110", "1110"),
        ("10", "00"),
        ("01", "00"),
    ):
        np.testing.assert_array_equal(filter_contact(_flags(given), 3), _flags(expected))
    np.testing.assert_array_equal(filter_contact(_flags("1000000011"), 3), _flags("0000000011"))
    # Width 5 removes inner runs of up to two frames and keeps runs of three.
    np.testing.assert_array_equal(
        filter_contact(_flags("0001100000111000"), 5), _flags("0000000000111000")
    )
    # Width 5 at the ends: a one-frame contact there is removed, a two-frame one kept (the
    # mirror counts its second frame twice), a dropout there is not filled.
    np.testing.assert_array_equal(filter_contact(_flags("1000000"), 5), _flags("0000000"))
    np.testing.assert_array_equal(filter_contact(_flags("1100000"), 5), _flags("1100000"))
    np.testing.assert_array_equal(filter_contact(_flags("1011111"), 5), _flags("1011111"))
    # Width 1 is the identity, and so is any width on one frame.
    np.testing.assert_array_equal(filter_contact(noisy, 1), noisy)
    np.testing.assert_array_equal(filter_contact(_flags("1"), 5), _flags("1"))
    # Exact flags of a grasp (what a VLM's intervals give, or the ground truth, here one that
    # releases at the last frame) are a fixed point.
    for exact in (clean, _flags("000111110")):
        np.testing.assert_array_equal(filter_contact(exact, 3), exact)


@pytest.mark.parametrize("width", [0, 2, -1])
def test_contact_filter_refuses_an_even_or_empty_width(width):
    with pytest.raises(ValueError, match="odd and positive"):
        filter_contact(_flags("0110"), width)
