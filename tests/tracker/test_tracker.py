"""The tracker: windowed optimisation, resume after interruption, modes, batches, retrace."""

import numpy as np
import pytest

from grag_jax.config import load_config
from grag_jax.formats import write_example_sequence
from grag_jax.tracker import (
    SequenceTracker,
    read_result,
    trace_count,
    track_sequence,
    track_sequences,
    write_result,
)

# Small everything so that one compile serves the module (shapes are what compiles).
OVERRIDES = [
    "window.steps=4",
    "sog.num_object_gaussians=64",
    "sog.max_image_gaussians=64",
    "sog.num_neighbours=8",
]


@pytest.fixture(scope="module")
def config():
    return load_config(overrides=OVERRIDES)


@pytest.fixture(scope="module")
def sequences(tmp_path_factory):
    root = tmp_path_factory.mktemp("seqs")
    return [write_example_sequence(root / f"s{i}", num_frames=17, width=64, height=48, seed=i)
            for i in range(2)]


def test_sequential_covers_every_frame(sequences, config, tmp_path):
    result = track_sequence(sequences[0], tmp_path / "out", config)
    n = 17
    assert result.state.object_t.shape == (n, 3) and result.state.joints3d.shape == (n, 21, 3)
    assert result.loss_history.shape == (3, 4)  # windows at 0, 7, 14
    assert np.all(np.isfinite(result.loss_history))
    rot = result.state.object_R
    np.testing.assert_allclose(rot @ np.swapaxes(rot, 1, 2), np.broadcast_to(np.eye(3), rot.shape),
                               atol=1e-9)
    lo, hi = config.optimizer.object_scale_clamp
    assert lo <= result.state.object_scale <= hi
    write_result(tmp_path / "out", result, config)
    state, arrays = read_result(tmp_path / "out")
    np.testing.assert_array_equal(state.object_t, result.state.object_t)
    assert arrays["loss_history"].shape == (3, 4)
    assert (tmp_path / "out" / "config.toml").is_file()


def test_interrupted_run_resumes_to_the_same_result(sequences, config, tmp_path):
    full = track_sequence(sequences[0], tmp_path / "full", config)
    partial = track_sequence(sequences[0], tmp_path / "cut", config, stop_after=1)
    assert partial is None
    assert sorted(p.name for p in (tmp_path / "cut" / "checkpoints").glob("window_*.npz")) == [
        "window_00000.npz"]
    resumed = track_sequence(sequences[0], tmp_path / "cut", config)
    np.testing.assert_array_equal(resumed.state.object_t, full.state.object_t)
    np.testing.assert_array_equal(resumed.state.object_R, full.state.object_R)
    np.testing.assert_array_equal(resumed.state.hand_pose, full.state.hand_pose)
    assert resumed.state.object_scale == full.state.object_scale
    np.testing.assert_array_equal(resumed.loss_history, full.loss_history)


def test_checkpoints_of_other_settings_are_refused(sequences, config, tmp_path):
    track_sequence(sequences[0], tmp_path / "o", config, stop_after=1)
    other = config.replace(**{"weights.sog": 1.0})
    with pytest.raises(RuntimeError, match="--restart"):
        track_sequence(sequences[0], tmp_path / "o", other)


def test_no_retrace_when_values_change(sequences, config, tmp_path):
    track_sequence(sequences[0], None, config)
    before = trace_count()
    # Other data values, other weights and learning rates: same shapes, no new trace.
    changed = config.replace(**{"weights.depth": 10.0, "optimizer.lr_object_translation": 1e-2})
    track_sequence(sequences[1], None, changed)
    assert trace_count() == before


def test_parallel_mode_reconciles_overlaps(sequences, config):
    result = track_sequence(sequences[0], None, config, mode="parallel", parallel_chunk=4)
    assert result.loss_history.shape == (3, 4)
    assert np.all(np.isfinite(result.state.object_t))
    lo, hi = config.optimizer.object_scale_clamp
    assert lo <= result.state.object_scale <= hi


def test_batch_of_sequences_matches_one_by_one(sequences, config):
    singles = [track_sequence(s, None, config) for s in sequences]
    trackers = [SequenceTracker(s, None, config) for s in sequences]
    batched = track_sequences(trackers)
    for one, many in zip(singles, batched, strict=True):
        np.testing.assert_allclose(many.state.object_t, one.state.object_t, atol=1e-9)
        np.testing.assert_allclose(many.state.hand_transl, one.state.hand_transl, atol=1e-9)
