"""The tracker's guards: lock first, earlier outputs never mixed in, damage and divergence."""

import json
import subprocess
import sys
import time

import numpy as np
import pytest
from reliability_helpers import fake_result

from grag_jax.config import GragConfig, load_config
from grag_jax.formats import LOCK_FILE
from grag_jax.tracker import (
    OutputLockedError,
    SequenceTracker,
    WindowDivergedError,
    publish_outputs,
)

OVERRIDES = ["window.steps=4", "sog.num_object_gaussians=64", "sog.max_image_gaussians=64"]


@pytest.fixture(scope="module")
def config():
    return load_config(overrides=OVERRIDES + ["sog.num_neighbours=8"])


def _window_arrays(tracker, k, value=0.0):
    sl = tracker.window_slice(k)
    t = sl.stop - sl.start
    return {
        "object_R": np.eye(3)[None].repeat(t, 0),
        "object_t": np.full((t, 3), value),
        "hand_pose": np.zeros((t, 45)),
        "hand_global_orient": np.zeros((t, 3)),
        "hand_transl": np.zeros((t, 3)),
        "object_scale": np.asarray(1.0),
        "hand_scale": np.asarray(1.0),
        "depth_scale": np.asarray(1.0),
        "loss_history": np.array([3.0, 2.0, 1.5, 1.2]),
        "start": np.asarray(sl.start),
    }


def test_restart_unpublishes_the_earlier_run_and_keeps_foreign_files(
    example_sequence, tmp_path, config
):
    out = tmp_path / "out"
    publish_outputs(out, fake_result(example_sequence), GragConfig(), run_key="earlier")
    (out / "mine.txt").write_text("keep")
    tracker = SequenceTracker(example_sequence, out, config)
    # Another run's outputs are removed before this run starts: never beside its results.
    assert not (out / "result.npz").exists() and not (out / "outputs.json").exists()
    assert (out / "mine.txt").is_file()
    publish_outputs(out, fake_result(example_sequence), config, run_key=tracker.run_key)
    tracker.release()
    SequenceTracker(example_sequence, out, config).release()  # same run: outputs kept
    assert (out / "result.npz").is_file()
    SequenceTracker(example_sequence, out, config, restart=True).release()
    assert not (out / "result.npz").exists() and (out / "mine.txt").is_file()


def test_a_diverged_window_is_refused_and_not_checkpointed(example_sequence, tmp_path, config):
    tracker = SequenceTracker(example_sequence, tmp_path / "out", config)
    arrays = _window_arrays(tracker, 1)
    arrays["object_t"][1, 0] = np.nan
    arrays["loss_history"][2:] = np.nan
    with pytest.raises(
        WindowDivergedError, match=r"window 1 \(frames 7-8\).*last finite loss 2 at step 1"
    ):
        tracker.accept(1, arrays)
    assert not tracker.store.has(1)
    tracker.release()


def test_a_damaged_checkpoint_is_recomputed(example_sequence, tmp_path, config):
    out = tmp_path / "out"
    tracker = SequenceTracker(example_sequence, out, config)
    tracker.accept(0, _window_arrays(tracker, 0, 0.5))
    tracker.accept(1, _window_arrays(tracker, 1, 0.5))
    tracker.release()
    path = tracker.store.path(1)
    path.write_bytes(path.read_bytes()[:200])
    again = SequenceTracker(example_sequence, out, config)
    assert again.resume() == [0]
    assert not path.exists() and "recomputing window 1" in again.notes[0]
    again.release()


def test_a_second_process_is_refused_before_any_work(example_sequence, tmp_path, config):
    out = tmp_path / "out"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from grag_jax.tracker import OutputLock; "
            "OutputLock.acquire(sys.argv[1]); print('held', flush=True); time.sleep(60)",
            str(out),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        t0 = time.perf_counter()
        with pytest.raises(OutputLockedError, match=f"pid {holder.pid}"):
            SequenceTracker(example_sequence, out, config)
        assert time.perf_counter() - t0 < 5
    finally:
        holder.kill()
        holder.wait()
    # The holder was killed: its record is stale, the next run takes over and says so.
    tracker = SequenceTracker(example_sequence, out, config)
    assert any("ended without releasing" in n for n in tracker.notes)
    assert json.loads((out / LOCK_FILE).read_text())["pid"] != holder.pid
    tracker.release()
