"""The depth map's global scale is estimated, not passed on to every depth.

Monocular metric depth is right up to a global factor; a depth term that reads it as metric
moves the hand and the object along their rays by that factor. With the depth map's scale a
variable (``optimizer.lr_depth_scale``), the hand's image size decides it.
"""

import numpy as np
import pytest

from grag_jax.config import load_config
from grag_jax.evaluation import evaluate_sequence
from grag_jax.synth import SynthConfig, generate_sequence
from grag_jax.tracker import SequenceTracker, track_sequence

#: The depth map's error: it reads every depth 8 % too near.
MAP_SCALE = 0.92


@pytest.fixture(scope="module")
def scaled_depth_sequence(tmp_path_factory):
    """Exact inputs except the depth map, which is ``MAP_SCALE`` times the true depth."""
    cfg = SynthConfig(
        object="printed_box", num_frames=15, width=160, height=120, noise="none", seed=0
    )
    root = tmp_path_factory.mktemp("depth_scale") / "box"
    generate_sequence(cfg, root)
    depth = np.load(root / "depth.npy")
    np.save(root / "depth.npy", (depth * MAP_SCALE).astype(depth.dtype))
    return root


def _track(seq, overrides):
    config = load_config(overrides=[*overrides])
    result = track_sequence(seq, None, config, mode="sequential")
    return evaluate_sequence(result.state, seq, icp_random_starts=0)["summary"], result


def _mean_object_distance(root) -> float:
    """Mean camera distance of the true object centre (metres)."""
    gt = np.load(root / "gt" / "gt.npz")
    cam = np.load(root / "cameras.npz")
    centres = np.einsum("tij,tj->ti", cam["R_wc"], gt["object_t"]) + cam["t_wc"]
    return float(np.mean(np.linalg.norm(centres, axis=1)))


@pytest.mark.slow  # two tracked windows of 100 steps (about 100 s on two cores)
def test_the_hand_fixes_the_depth_maps_scale(scaled_depth_sequence):
    summary, result = _track(scaled_depth_sequence, [])
    # Read as metric (the paper's reading, `optimizer.lr_depth_scale=0`) the object follows
    # the map to 8 % of its distance (measured: 42.5 mm). Estimated, the map is read with
    # (nearly) 1 / MAP_SCALE. Two windows do not reach it: the hand's image size is a weak
    # signal against the depth term's pull, and the scale, the hand and the object must
    # move together along the ray (measured: 1.058 of 1.087, translation 19.2 mm; the
    # suite's longer sequences get within 0.01-0.04 of their scales, README).
    metric_error_mm = 1000.0 * (1.0 - MAP_SCALE) * _mean_object_distance(scaled_depth_sequence)
    target = 1.0 / MAP_SCALE
    assert result.depth_scale - 1.0 > 0.5 * (target - 1.0)
    assert result.depth_scale < target + 0.01
    assert summary["trans_err_mm"] < 0.6 * metric_error_mm


def _window_result(tracker, k, depth_scale):
    """Window k's result arrays as a solve returns them, with the given depth scale."""
    sl = tracker.window_slice(k)
    arrays = {key: np.array(tracker.estimate[key][sl]) for key in tracker.estimate}
    arrays.update(object_scale=1.0, hand_scale=1.0, depth_scale=depth_scale)
    arrays.update(loss_history=np.array([2.0, 1.0]), start=np.asarray(sl.start))
    return arrays


def test_sequential_windows_carry_the_depth_scale_and_parallel_ones_take_the_median(
    scaled_depth_sequence,
):
    config = load_config()
    sequential = SequenceTracker(scaled_depth_sequence, None, config, mode="sequential")
    assert float(sequential.task(0).y0.depth_scale) == 1.0
    sequential.accept(0, _window_result(sequential, 0, 1.07), save=False)
    # The next window starts where the last one ended, as the object and hand scales do.
    assert float(sequential.task(1).y0.depth_scale) == pytest.approx(1.07)
    # A parallel window starts metric; the windows' estimates are reconciled by their median.
    parallel = SequenceTracker(scaled_depth_sequence, None, config, mode="parallel")
    scales = [1.10, 1.02, 1.05][: parallel.num_windows]
    for k, value in enumerate(scales):
        assert float(parallel.task(k, from_init=True).y0.depth_scale) == 1.0
        parallel.accept(k, _window_result(parallel, k, value), save=False)
    parallel.reconcile()
    assert parallel.depth_scale == pytest.approx(float(np.median(scales)))
    assert parallel.num_windows >= 2
