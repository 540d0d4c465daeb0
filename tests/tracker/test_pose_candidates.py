"""Single-frame flips and jumps of the initial object pose are undone before the solve."""

import shutil

import jax
import numpy as np
import pytest

from grag_jax.config import load_config
from grag_jax.geometry import so3_exp, so3_log
from grag_jax.synth import SynthConfig, generate_sequence
from grag_jax.tracker import (
    SequenceTracker,
    consensus_frame,
    principal_flips,
    temporal_outliers,
    track_sequence,
)

# Frames of the second window (frames 7-14), far from its edges; at 24 frames the true
# object turns at most ~8 degrees per frame.
FLIPPED, JUMPED = 10, 13
WINDOW, START = 1, 7


@pytest.fixture(scope="module")
def exact_sequence(tmp_path_factory):
    cfg = SynthConfig(
        object="printed_box", num_frames=24, width=320, height=240, noise="none", seed=0
    )
    return generate_sequence(cfg, tmp_path_factory.mktemp("cand") / "box")


def _angle_deg(a, b):
    return float(np.degrees(np.linalg.norm(np.asarray(so3_log(a @ b.T)))))


def _corrupted(seq, out, flip_axis):
    """A copy of ``seq`` whose init has frame FLIPPED turned 180 degrees about a principal
    axis (about the asset centre) and frame JUMPED rotated 30 degrees."""
    shutil.copytree(seq, out)
    tracker = SequenceTracker(seq, None, load_config(), mode="parallel")
    flips, centre = (
        np.asarray(a, np.float64) for a in principal_flips(tracker.models.object_sog.means)
    )
    init = dict(np.load(seq / "init.npz"))
    rot, trans, s = init["object_R"].copy(), init["object_t"].copy(), float(init["object_scale"])
    new = rot[FLIPPED] @ flips[flip_axis]
    trans[FLIPPED] += s * (rot[FLIPPED] - new) @ centre
    rot[FLIPPED] = new
    jump = np.asarray(so3_exp(np.radians(30.0) * np.array([0.0, 0.6, 0.8])), np.float64)
    new = jump @ rot[JUMPED]
    trans[JUMPED] += s * (rot[JUMPED] - new) @ centre
    rot[JUMPED] = new
    init["object_R"], init["object_t"] = rot, trans
    np.savez(out / "init.npz", **init)
    return out


@pytest.fixture(scope="module")
def corrupted(exact_sequence, tmp_path_factory):
    return _corrupted(exact_sequence, tmp_path_factory.mktemp("cand") / "box", flip_axis=0)


def _window_choice(exact_sequence, corrupted):
    """The truth, the corrupted sequence's window WINDOW (task and objective arguments) and
    a jitted `choose_pose_candidates`."""
    import equinox as eqx
    from tracker_helpers import task_args

    from grag_jax.tracker import choose_pose_candidates

    gt = np.load(exact_sequence / "gt" / "gt.npz", allow_pickle=True)["object_R"]
    config = load_config()
    tracker = SequenceTracker(corrupted, None, config, mode="parallel")
    task = tracker.task(WINDOW, from_init=True)
    return gt, task, task_args(tracker, task, config), eqx.filter_jit(choose_pose_candidates)


def test_candidates_undo_a_flip_and_a_jump_and_leave_other_frames(exact_sequence, corrupted):
    from grag_jax.objective import object_pose

    gt, task, args, choose = _window_choice(exact_sequence, corrupted)
    config = load_config()
    y, choice = choose(task.y0, args, 0.1, np.radians(15.0))
    rot = np.asarray(object_pose(y, args.data.object_rotation_ref)[0], np.float64)
    before = np.asarray(args.data.object_rotation_ref, np.float64)
    gt = gt[START : START + 8]
    flipped, jumped = FLIPPED - START, JUMPED - START
    assert _angle_deg(before[flipped], gt[flipped]) > 170.0
    assert _angle_deg(before[jumped], gt[jumped]) > 29.0
    for t in (flipped, jumped):
        assert int(choice[t]) != 0
        assert _angle_deg(rot[t], gt[t]) < 10.0
    others = [t for t in range(8) if t not in (flipped, jumped)]
    assert np.all(np.asarray(choice)[others] == 0)
    np.testing.assert_allclose(rot[others], before[others], atol=1e-5)
    # The asset centre stays where the frame's own pose put it.
    flips, centre = (np.asarray(a, np.float64) for a in principal_flips(task.object_sog.means))
    s = float(task.y0.object_scale)
    c_before = s * before[flipped] @ centre + np.asarray(task.y0.object_translation)[flipped]
    c_after = s * rot[flipped] @ centre + np.asarray(y.object_translation)[flipped]
    np.testing.assert_allclose(c_after, c_before, atol=1e-5)
    # Nothing is an outlier at the truth: the exact sequence keeps every frame.
    exact = SequenceTracker(exact_sequence, None, config, mode="parallel").task(
        WINDOW, from_init=True
    )
    y_exact, choice_exact = choose(exact.y0, args.replace(data=exact.data), 0.1, np.radians(15.0))
    assert np.all(np.asarray(choice_exact) == 0)
    # ... and with no outlier the variables pass unchanged, bit for bit (the candidates are
    # not evaluated then: `lax.cond`).
    for a, b in zip(jax.tree.leaves(y_exact), jax.tree.leaves(exact.y0), strict=True):
        np.testing.assert_array_equal(a, b)


def test_the_smoothness_terms_judge_when_the_data_terms_cannot(exact_sequence, corrupted):
    # With every data term silent the candidates' data losses tie, and a frame would keep
    # its flip (no gain above the margin); the smoothness terms around it (the neighbours at
    # their own poses) charge the flip for its half turn, as the solve would.
    import equinox as eqx

    from grag_jax.objective import TERM_NAMES, object_pose

    gt, task, args, choose = _window_choice(exact_sequence, corrupted)
    silent = eqx.tree_at(
        lambda w: tuple(getattr(w, t) for t in TERM_NAMES),
        args.weights,
        tuple(getattr(args.weights, t) * (t == "smoothness") for t in TERM_NAMES),
    )
    flipped = FLIPPED - START
    y, choice = choose(task.y0, args.replace(weights=silent), 0.1, np.radians(15.0))
    rot = np.asarray(object_pose(y, args.data.object_rotation_ref)[0], np.float64)
    assert int(choice[flipped]) != 0
    assert _angle_deg(rot[flipped], gt[FLIPPED]) < 35.0  # at most a neighbour's turn away
    no_terms = args.replace(weights=silent, config=args.config.replace(use_smoothness=False))
    _, kept = choose(task.y0, no_terms, 0.1, np.radians(15.0))
    assert int(kept[flipped]) == 0


@pytest.mark.slow  # two tracking runs (about 2 minutes); the choice itself is tested above
def test_tracking_ends_near_the_truth_on_flipped_and_jumped_frames(exact_sequence, corrupted):
    gt = np.load(exact_sequence / "gt" / "gt.npz", allow_pickle=True)["object_R"]
    config = load_config(overrides=["window.steps=10"])
    tracked = np.asarray(track_sequence(corrupted, None, config, mode="parallel").state.object_R)
    assert _angle_deg(tracked[FLIPPED], gt[FLIPPED]) < 10.0
    assert _angle_deg(tracked[JUMPED], gt[JUMPED]) < 10.0
    off = load_config(overrides=["window.steps=10", "window.pose_candidates=false"])
    stays = np.asarray(track_sequence(corrupted, None, off, mode="parallel").state.object_R)
    assert _angle_deg(stays[FLIPPED], gt[FLIPPED]) > 90.0


def test_temporal_outliers_need_agreeing_neighbours():
    base = np.asarray(so3_exp(np.radians(np.outer(np.arange(8), [0.0, 3.0, 0.0]))))
    jumped = base.copy()
    jumped[4] = np.asarray(so3_exp(np.radians([40.0, 0.0, 0.0]))) @ base[4]
    valid = np.ones(8, bool)
    flagged = np.asarray(temporal_outliers(jumped, valid, np.radians(15.0)))
    # Only the jumped frame: its neighbours' own neighbours disagree.
    np.testing.assert_array_equal(flagged, np.arange(8) == 4)
    # A jump at the window's first frame, judged by the next two.
    first = base.copy()
    first[0] = jumped[4] @ base[4].T @ base[0]
    assert bool(temporal_outliers(first, valid, np.radians(15.0))[0])
    # ... also when those two are a full threshold apart (Stage 2's jitter at the edge).
    jitter = first.copy()
    jitter[1] = np.asarray(so3_exp(np.radians([0.0, 0.0, 20.0]))) @ base[1]
    assert bool(temporal_outliers(jitter, valid, np.radians(15.0))[0])
    last = base.copy()
    last[7] = np.asarray(so3_exp(np.radians([180.0, 0.0, 0.0]))) @ base[7]
    last[6] = np.asarray(so3_exp(np.radians([0.0, 0.0, 20.0]))) @ base[6]
    np.testing.assert_array_equal(
        np.asarray(temporal_outliers(last, valid, np.radians(15.0))), np.arange(8) == 7
    )
    # Fast but smooth motion (12 deg per frame) is no outlier anywhere.
    fast = np.asarray(so3_exp(np.radians(np.outer(np.arange(8), [0.0, 12.0, 0.0]))))
    assert not np.any(np.asarray(temporal_outliers(fast, valid, np.radians(15.0))))
    # Two consecutive flips: judged together by the frames before and after them.
    double = base.copy()
    double[3:5] = np.asarray(so3_exp(np.radians([180.0, 0.0, 0.0]))) @ base[3:5]
    flagged = np.asarray(temporal_outliers(double, valid, np.radians(15.0)))
    np.testing.assert_array_equal(flagged, (np.arange(8) == 3) | (np.arange(8) == 4))
    # ... but not when those frames disagree too (three frames off in a row).
    triple = base.copy()
    triple[3:6] = double[3] @ base[3].T @ base[3:6]
    assert not np.any(np.asarray(temporal_outliers(triple, valid, np.radians(15.0)))[2:7])
    # A repeated flip on a window's first two frames (parallel mode: no earlier frame),
    # outvoted by the three agreeing frames after it; the same at the window's end.
    start_pair = base.copy()
    start_pair[:2] = double[3] @ base[3].T @ base[:2]
    flagged = np.asarray(temporal_outliers(start_pair, valid, np.radians(15.0)))
    np.testing.assert_array_equal(flagged, np.arange(8) < 2)
    end_pair = base.copy()
    end_pair[6:] = double[3] @ base[3].T @ base[6:]
    flagged = np.asarray(temporal_outliers(end_pair, valid, np.radians(15.0)))
    np.testing.assert_array_equal(flagged, np.arange(8) >= 6)
    # ... not when the frames after it do not agree among themselves (no majority to follow).
    split = start_pair.copy()
    split[4:] = np.asarray(so3_exp(np.radians([0.0, 0.0, 90.0]))) @ base[4:]
    assert not np.any(np.asarray(temporal_outliers(split, valid, np.radians(15.0)))[:2])
    # Padding frames are neither outliers nor neighbours.
    pad = jumped.copy()
    pad[5:] = jumped[4]
    mask = np.arange(8) < 5
    flagged = np.asarray(temporal_outliers(pad, mask, np.radians(15.0)))
    assert not np.any(flagged[5:])
    assert bool(flagged[4])


def test_a_flipped_pair_is_judged_against_the_frames_beyond_it():
    """The candidates of each frame of a flipped pair at a window's start: its flip agrees
    with the first good frame (the anchor beyond its partner), and the anchor rotations are
    offered as the jump candidates."""
    from grag_jax.tracker._candidates import _candidate_rotations

    base = np.asarray(so3_exp(np.radians(np.outer(np.arange(8), [0.0, 3.0, 0.0]))))
    half = np.asarray(so3_exp(np.radians([180.0, 0.0, 0.0])))
    own = base.copy()
    own[:2] = base[:2] @ half  # a half turn about the object's own x axis
    valid = np.ones(8, bool)
    movable = np.asarray(temporal_outliers(own, valid, np.radians(15.0)))
    flips = np.stack([half, np.eye(3), np.eye(3)])  # the object's flips (body frame)
    rots, to_neighbour = _candidate_rotations(own, flips, valid, movable)
    rots, to_neighbour = np.asarray(rots), np.degrees(np.asarray(to_neighbour))
    for t in (0, 1):
        assert _angle_deg(rots[1, t], base[t]) < 1e-4  # the flip undoes it
        assert to_neighbour[1, t] < 10.0  # and agrees with frame 2, the first anchor
        assert to_neighbour[0, t] > 170.0  # its own pose agrees with no anchor
        assert _angle_deg(rots[5, t], base[2]) < 1e-6  # the later anchor's rotation
    # A frame between two anchors is offered both; one without an earlier anchor gets no
    # eligible earlier candidate (the angle is to the nearer anchor that exists).
    assert _angle_deg(rots[4, 3], base[2]) < 1e-6 and _angle_deg(rots[5, 3], base[4]) < 1e-6


def test_principal_flips_are_half_turns_about_the_principal_axes():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(500, 3)) * np.array([0.05, 0.02, 0.01]) + np.array([0.1, 0.0, 0.3])
    flips, centre = (np.asarray(a) for a in principal_flips(pts))
    np.testing.assert_allclose(centre, pts.mean(0), atol=1e-6)
    for f in flips:
        np.testing.assert_allclose(f @ f.T, np.eye(3), atol=1e-5)
        assert np.linalg.det(f) == pytest.approx(1.0, abs=1e-5)
        assert np.trace(f) == pytest.approx(-1.0, abs=1e-5)  # a rotation by pi
    # The largest-variance axis is x here: its flip leaves x and turns y, z.
    np.testing.assert_allclose(np.abs(np.diag(flips[2])), [1.0, 1.0, 1.0], atol=1e-3)
    assert flips[2][0, 0] == pytest.approx(1.0, abs=1e-3)


def _turn(axis_angle):
    return np.asarray(so3_exp(np.asarray(axis_angle, np.float64)))


def test_consensus_frame_skips_a_replaced_flip():
    rng = np.random.default_rng(3)
    initial = np.stack([_turn(rng.normal(size=3)) for _ in range(8)])
    bias = _turn([0.0, 0.0, 0.1])  # every frame corrected by about 6 degrees
    refined = bias @ initial
    assert consensus_frame(refined, initial, 15.0) == 7  # all agree: the latest
    # The last frame's initial pose was flipped and the candidates put it right: its
    # correction is a half turn, and the frame before it carries the window's correction.
    refined[7] = _turn([np.pi, 0.0, 0.0]) @ refined[7]
    assert consensus_frame(refined, initial, 15.0) == 6
    refined[6] = _turn([0.0, 0.5, 0.0]) @ refined[6]  # a 29-degree jump too
    assert consensus_frame(refined, initial, 15.0) == 5
    assert consensus_frame(refined[:1], initial[:1], 15.0) == 0


def test_sequential_warm_start_does_not_carry_a_flip(exact_sequence):
    """Window 1's new frames take the correction of the frames that agree, not the shared
    frame's half turn (a flipped initial frame that the candidates replaced)."""
    config = load_config()
    tracker = SequenceTracker(exact_sequence, None, config, mode="sequential")
    init_r, init_t = tracker.init.object_R, tracker.init.object_t
    prev, new = tracker.window_slice(0), tracker.window_slice(1)
    bias, offset = _turn([0.0, 0.1, 0.0]), np.array([0.0, 0.0, 0.01])
    tracker.estimate["object_R"][prev] = bias @ init_r[prev]
    tracker.estimate["object_t"][prev] = init_t[prev] + offset
    anchor = new.start
    tracker.estimate["object_R"][anchor] = _turn([0.0, 0.0, np.pi]) @ bias @ init_r[anchor]
    tracker.estimate["object_t"][anchor] = init_t[anchor] + 5 * offset
    tracker._warm_start(1)
    later = slice(anchor + 1, new.stop)
    np.testing.assert_allclose(tracker.estimate["object_R"][later], bias @ init_r[later], atol=1e-9)
    np.testing.assert_allclose(tracker.estimate["object_t"][later], init_t[later] + offset)


def test_agreeing_estimate_follows_the_neighbours():
    from grag_jax.tracker import agreeing_estimate

    neighbours = np.stack([_turn([0.0, 0.05 * k, 0.0]) for k in (-2, -1, 1, 2)])
    good, flipped = _turn([0.0, 0.0, 0.0]), _turn([np.pi, 0.0, 0.0])
    assert agreeing_estimate(np.stack([flipped, good]), neighbours, 15.0) == 1
    assert agreeing_estimate(np.stack([good, flipped]), neighbours, 15.0) == 0
    # Equal support: the nearer one; no neighbours: the first.
    near, far = _turn([0.0, 0.0, 0.1]), _turn([0.0, 0.0, 0.3])
    assert agreeing_estimate(np.stack([far, near]), neighbours, 15.0) == 1
    assert agreeing_estimate(np.stack([far, near]), neighbours[:0], 15.0) == 0


def test_parallel_reconciliation_does_not_average_a_flip_with_its_undoing(exact_sequence):
    # Frame 7 is the last of window 0 and the first of window 1. One window returns it
    # flipped, the other as it was: the frame takes the estimate its neighbours agree with,
    # where the quaternion average of the two would be 90 degrees off both.
    gt = np.load(exact_sequence / "gt" / "gt.npz", allow_pickle=True)["object_R"]
    flip = _turn([np.pi, 0.0, 0.0])
    for bad_window in (0, 1):
        tracker = SequenceTracker(exact_sequence, None, load_config(), mode="parallel")
        assert tracker.starts[1] == START
        for k in range(tracker.num_windows):
            sl = tracker.window_slice(k)
            arrays = {key: np.array(tracker.estimate[key][sl]) for key in tracker.estimate}
            arrays["object_scale"], arrays["hand_scale"], arrays["depth_scale"] = 1.0, 1.0, 1.0
            if k == bad_window:
                i = START - sl.start
                arrays["object_R"][i] = arrays["object_R"][i] @ flip
                arrays["object_t"][i] += 0.05
            tracker._parallel_results[k] = arrays
            tracker.statuses[k] = "improved"
        tracker.reconcile()
        assert _angle_deg(tracker.estimate["object_R"][START], gt[START]) < 1e-6
        kept = tracker.init.object_t[START]
        np.testing.assert_allclose(tracker.estimate["object_t"][START], kept)
        # Frames the windows agree on are averaged as before (here: equal, so unchanged).
        shared = tracker.starts[2]
        assert _angle_deg(tracker.estimate["object_R"][shared], gt[shared]) < 1e-6
