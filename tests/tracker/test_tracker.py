"""The tracker: windowed optimisation, resume after interruption, modes, batches, retrace."""

import jax
import numpy as np
import pytest

from grag_jax.config import load_config
from grag_jax.formats import write_example_sequence
from grag_jax.runtime import count_traces
from grag_jax.tracker import (
    SequenceTracker,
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
    return [
        write_example_sequence(root / f"s{i}", num_frames=17, width=64, height=48, seed=i)
        for i in range(2)
    ]


def test_sequential_covers_every_frame(sequences, config, tmp_path):
    result = track_sequence(sequences[0], tmp_path / "out", config)
    n = 17
    assert result.state.object_t.shape == (n, 3) and result.state.joints3d.shape == (n, 21, 3)
    assert result.loss_history.shape == (3, 4)  # windows at 0, 7, 14
    assert np.all(np.isfinite(result.loss_history))
    rot = result.state.object_R
    np.testing.assert_allclose(
        rot @ np.swapaxes(rot, 1, 2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-9
    )
    lo, hi = config.optimizer.object_scale_clamp
    assert lo <= result.state.object_scale <= hi
    write_result(tmp_path / "out", result, config)
    from grag_jax.evaluation import load_result

    assert result.state.num_frames == n
    loaded = load_result(tmp_path / "out")
    np.testing.assert_array_equal(loaded.object_t, result.state.object_t)
    np.testing.assert_array_equal(loaded.joints3d, result.state.joints3d)
    assert np.load(tmp_path / "out" / "result.npz")["loss_history"].shape == (3, 4)
    assert (tmp_path / "out" / "config.toml").is_file()


def test_interrupted_run_resumes_to_the_same_result(sequences, config, tmp_path):
    full = track_sequence(sequences[0], tmp_path / "full", config)
    partial = track_sequence(sequences[0], tmp_path / "cut", config, stop_after=1)
    assert partial is None
    assert sorted(p.name for p in (tmp_path / "cut" / "checkpoints").glob("window_*.npz")) == [
        "window_00000.npz"
    ]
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
    # Other data values, other weights and learning rates: same shapes, no new trace at all.
    changed = config.replace(**{"weights.depth": 10.0, "optimizer.lr_object_translation": 1e-2})
    with count_traces() as second:
        track_sequence(sequences[1], None, changed)
    assert not second, f"retraced: {dict(second)}"


def test_rerun_loads_the_stored_window_program(sequences, config, tmp_path, monkeypatch):
    import grag_jax.runtime._program_store as store

    monkeypatch.setattr(store, "program_store_folder", lambda: tmp_path)
    monkeypatch.setattr(store, "_LOADED", {})
    first = track_sequence(sequences[0], None, config)
    assert len(list(tmp_path.glob("window_solve-*"))) == 1
    # A later process: nothing loaded yet; the stored program is read, the objective is not
    # traced (an export traces `flat`, the objective inside it), and the result is the same.
    monkeypatch.setattr(store, "_LOADED", {})
    with count_traces() as traces:
        again = track_sequence(sequences[0], None, config)
    objective = {"flat", "_solve_single_traced", "stage3_objective"}
    assert not objective & set(traces), dict(traces)
    arrays, again_arrays = first.state.to_arrays(), again.state.to_arrays()
    assert arrays.keys() == again_arrays.keys()
    for key, value in arrays.items():
        np.testing.assert_array_equal(value, again_arrays[key], err_msg=key)
    np.testing.assert_array_equal(first.loss_history, again.loss_history)


def test_parallel_mode_reconciles_overlaps(sequences, config):
    result = track_sequence(sequences[0], None, config, mode="parallel", parallel_chunk=4)
    assert result.loss_history.shape == (3, 4)
    assert np.all(np.isfinite(result.state.object_t))
    lo, hi = config.optimizer.object_scale_clamp
    assert lo <= result.state.object_scale <= hi


def test_each_mode_solves_with_its_rate_factors(sequences, config, monkeypatch):
    """Parallel windows (from the initialisation) take the parallel factors of the object's
    and the hand's rates; sequential ones the object scale's factor alone."""
    import dataclasses

    from grag_jax.tracker import _track

    seen = []
    solve = _track.solve_tasks

    def recording(*args, **kwargs):
        seen.append((kwargs["object_lr_factors"], kwargs["hand_lr_factors"]))
        return solve(*args, **kwargs)

    monkeypatch.setattr(_track, "solve_tasks", recording)
    opt = dataclasses.replace(
        config.optimizer,
        parallel_object_lr_factor=2.5,
        parallel_object_scale_factor=7.0,
        parallel_hand_lr_factor=1.5,
        sequential_object_scale_factor=4.0,
    )
    faster = dataclasses.replace(config, optimizer=opt)
    track_sequence(sequences[0], None, faster, mode="parallel", stop_after=1)
    track_sequence(sequences[0], None, faster, mode="sequential", stop_after=1)
    assert seen == [((2.5, 1.0, 7.0), (1.5, 1.5)), ((1.0, 1.0, 4.0), (1.0, 1.0))]


def test_batch_of_sequences_matches_one_by_one(sequences, config):
    singles = [track_sequence(s, None, config) for s in sequences]
    trackers = [SequenceTracker(s, None, config) for s in sequences]
    batched = track_sequences(trackers)
    for one, many in zip(singles, batched, strict=True):
        # The first window is the same computation, batched: equal up to reduction order.
        np.testing.assert_allclose(many.state.object_t[:8], one.state.object_t[:8], atol=1e-6)
        np.testing.assert_allclose(many.loss_history[0], one.loss_history[0], rtol=1e-6)
        # Later windows start from those results; the objective's discrete choices (visibility
        # gate, contour, neighbour cells) can amplify 1e-8 differences to about a millimetre.
        np.testing.assert_allclose(many.state.object_t, one.state.object_t, atol=5e-3)
        np.testing.assert_allclose(many.state.hand_transl, one.state.hand_transl, atol=5e-3)


def test_track_command_writes_documented_outputs(sequences, tmp_path, capsys):
    from grag_jax.cli import main

    out = tmp_path / "cli"
    args = [
        "track",
        str(sequences[0]),
        "--out",
        str(out),
        "--quiet",
        "--float64",
        "--meshes",
        "ply",
        *[a for o in OVERRIDES for a in ("--set", o)],
    ]
    assert main(args) == 0
    for name in (
        "result.npz",
        "result.json",
        "config.toml",
        "checkpoints/manifest.json",
        "meshes/hand_000000.ply",
        "meshes/object_000016.ply",
    ):
        assert (out / name).is_file(), name
    from grag_jax.config import load_config as load

    assert load(out / "config.toml").window.steps == 4
    # Running again resumes from the checkpoints: nothing left to solve, same result.
    first = np.load(out / "result.npz")["object_t"]
    assert main(args) == 0
    np.testing.assert_array_equal(np.load(out / "result.npz")["object_t"], first)
    broken = tmp_path / "broken"
    import shutil

    shutil.copytree(sequences[0], broken)
    (broken / "init.npz").unlink()
    assert main(["track", str(broken), "--out", str(tmp_path / "x"), "--quiet"]) == 2
    assert "init.npz: missing file" in capsys.readouterr().out


@pytest.mark.slow
def test_killed_process_resumes_to_the_same_result(sequences, tmp_path):
    """Kill -9 a real `grag-jax track` process mid-sequence, rerun, compare (slow: 3 compiles)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    sets = [a for o in OVERRIDES + ["window.steps=30"] for a in ("--set", o)]

    def command(out):
        return [
            sys.executable,
            "-m",
            "grag_jax",
            "track",
            str(sequences[0]),
            "--out",
            str(out),
            "--quiet",
            *sets,
        ]

    subprocess.run(command(tmp_path / "full"), check=True, capture_output=True)
    proc = subprocess.Popen(
        command(tmp_path / "cut"), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    first = tmp_path / "cut" / "checkpoints" / "window_00000.npz"
    deadline = time.time() + 600
    while not first.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert first.exists() and not (tmp_path / "cut" / "result.npz").exists()
    subprocess.run(command(tmp_path / "cut"), check=True, capture_output=True)
    full = np.load(tmp_path / "full" / "result.npz")
    cut = np.load(tmp_path / "cut" / "result.npz")
    for key in ("object_R", "object_t", "hand_pose", "hand_transl", "joints3d"):
        np.testing.assert_array_equal(cut[key], full[key])


def test_padded_object_sdf_grid_gives_the_same_field():
    import jax.numpy as jnp

    from grag_jax.objective import build_object_shape, object_sdf
    from grag_jax.tracker._models import SDF_GRID_DIMS, pad_object_shape

    rng = np.random.default_rng(0)
    # An elongated object: its grid is far from cubic before padding.
    pts = rng.normal(size=(400, 3)) * np.array([0.08, 0.02, 0.03])
    shape = build_object_shape(pts, grid_size=40, dtype=np.float64)
    padded = pad_object_shape(shape, (SDF_GRID_DIMS,) * 3)
    assert padded.sdf.shape == (SDF_GRID_DIMS,) * 3 and shape.sdf.shape != padded.sdf.shape
    queries = jnp.asarray(rng.normal(size=(500, 3)) * np.array([0.1, 0.04, 0.05]))
    # Inside the original grid the field is identical; outside beyond one face too.
    np.testing.assert_allclose(object_sdf(padded, queries), object_sdf(shape, queries), atol=1e-9)
    far = jnp.asarray([[0.0, 0.3, 0.0], [0.0, 0.0, 0.4]])
    np.testing.assert_allclose(object_sdf(padded, far), object_sdf(shape, far), rtol=1e-6)


_SHARDED = r"""
import sys, json, numpy as np, jax
from grag_jax.runtime import use_cpu_devices
from grag_jax.tracker import SequenceTracker, track_sequences
use_cpu_devices(2)
jax.config.update("jax_enable_x64", True)
from grag_jax.config import load_config
from grag_jax.tracker import solve_layout
config = load_config(overrides=json.loads(sys.argv[1]))
trackers = [SequenceTracker(s, None, config) for s in sys.argv[2:4]]
results = track_sequences(trackers)
# One sequence alone: a batch of one window per call, its frames split over the devices.
from grag_jax.tracker import frame_split, objective_config, track_sequence
auto = config.replace(**{"terms.frame_devices": 0})
alone = track_sequence(sys.argv[2], None, auto)
np.savez(sys.argv[4], *[r.state.object_t for r in results], alone.state.object_t)
strategy, per_call = solve_layout(len(trackers))
split = [frame_split(objective_config(auto), config.window.size, b).frame_devices
         for b in (1, 2)]
print(json.dumps({"devices": len(jax.devices()), "strategy": strategy, "per_call": per_call,
                  "frame_devices": split}))
"""


# A subprocess compiles for 2 host devices (the path of `--cpu-devices 2`, bench_track.py): not
# marked slow, since it is the only test of the shard_map program (a lax.cond in it once
# broke only there).
@pytest.mark.slow  # a subprocess with its own compiles, then two single runs (~160 s)
def test_batch_sharded_over_forced_host_devices(sequences, config, tmp_path):
    """Two sequences on two CPU (host) devices, sharded along the batch axis: each device
    solves its own sequence (one window per device per call), with the results of
    single-sequence runs. One sequence alone, with ``terms.frame_devices = 0`` (auto), spreads
    each window's frames over both devices, with the same result."""
    import json
    import os
    import subprocess
    import sys

    env = dict(os.environ)
    out = tmp_path / "sharded.npz"
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            _SHARDED,
            json.dumps(OVERRIDES),
            str(sequences[0]),
            str(sequences[1]),
            str(out),
        ],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    layout = json.loads(proc.stdout.strip().splitlines()[-1])
    # A window alone: its frames over both devices; two windows: one per device, unsplit.
    assert layout == {"devices": 2, "strategy": "loop", "per_call": 2, "frame_devices": [2, 1]}
    sharded = np.load(out)
    for i, seq in enumerate(sequences):
        single = track_sequence(seq, None, config).state.object_t
        np.testing.assert_allclose(sharded[f"arr_{i}"][:8], single[:8], atol=1e-6)
        np.testing.assert_allclose(sharded[f"arr_{i}"], single, atol=5e-3)
        if i == 0:
            split = sharded["arr_2"]
            np.testing.assert_allclose(split[:8], single[:8], atol=1e-6)
            np.testing.assert_allclose(split, single, atol=5e-3)


def test_frame_split_follows_the_layout_and_refuses_what_cannot_run(sequences, config):
    """On one device nothing is split; an explicit count needs the devices and a window
    length it divides, and is refused in one line before any window is solved."""
    from grag_jax.config import ConfigError
    from grag_jax.tracker import frame_split, objective_config

    auto = objective_config(config.replace(**{"terms.frame_devices": 0}))
    assert frame_split(auto, 8, 1).frame_devices == 1  # one host device here
    with pytest.raises(ConfigError, match="terms.frame_devices = 2: needs that many host"):
        track_sequence(sequences[0], None, config.replace(**{"terms.frame_devices": 2}))


def test_cpu_devices_must_be_chosen_before_jax_runs():
    from grag_jax.runtime import use_cpu_devices

    jax.numpy.zeros(1).block_until_ready()  # the backend of this process is initialised
    with pytest.raises(RuntimeError, match="already run a computation"):
        use_cpu_devices(2)
    with pytest.raises(ValueError, match=">= 1"):
        use_cpu_devices(0)


def test_parallel_windows_take_larger_object_and_hand_rates():
    import dataclasses

    from grag_jax.config import OptimizerConfig
    from grag_jax.objective import HandVariables, WindowVariables
    from grag_jax.tracker import (
        learning_rates,
        parallel_hand_factors,
        parallel_object_factors,
        sequential_object_factors,
    )

    z = jax.numpy.zeros
    like = WindowVariables(
        z((2, 3)), z((2, 3)), z(()), z((2, 45)), z((2, 3)), z((2, 3)), z(()), z(())
    )
    opt = dataclasses.replace(
        OptimizerConfig(), parallel_object_lr_factor=2.5, parallel_object_scale_factor=7.0
    )
    chained = learning_rates(opt, like)
    from_init = learning_rates(opt, like, object_factors=parallel_object_factors(opt))
    assert float(chained.object_rotation) == opt.lr_object_rotation
    assert float(from_init.object_rotation) == 2.5 * opt.lr_object_rotation
    assert float(from_init.object_scale) == 7.0 * opt.lr_object_scale
    # Everything else keeps the paper's rate in both modes.
    for name in ("object_translation", "hand_pose", "hand_orient", "hand_translation"):
        assert float(getattr(from_init, name)) == float(getattr(chained, name)), name
    # The hand's articulation and translation go faster in parallel windows, its
    # orientation does not.
    opt = dataclasses.replace(opt, parallel_hand_lr_factor=2.0)
    from_init = learning_rates(
        opt,
        like,
        object_factors=parallel_object_factors(opt),
        hand_factors=parallel_hand_factors(opt),
    )
    assert float(from_init.hand_pose) == 2.0 * opt.lr_hand_articulation
    assert float(from_init.hand_translation) == 2.0 * opt.lr_hand_translation
    assert float(from_init.hand_orient) == opt.lr_hand_orientation
    # A two-hand window's second hand takes the tracked hand's rates.
    two = dataclasses.replace(
        like, other_hand=HandVariables(z((2, 45)), z((2, 3)), z((2, 3)), z(()))
    )
    other = learning_rates(opt, two, hand_factors=parallel_hand_factors(opt)).other_hand
    assert float(other.pose) == 2.0 * opt.lr_hand_articulation
    assert float(other.translation) == 2.0 * opt.lr_hand_translation
    assert float(other.orient) == opt.lr_hand_orientation
    assert float(from_init.hand_scale) == opt.lr_hand_scale
    assert float(chained.depth_scale) == opt.lr_depth_scale
    assert float(learning_rates(opt, like, depth_factor=2.5).depth_scale) == (
        2.5 * opt.lr_depth_scale
    )
    # A sequential window raises the object's scale rate alone.
    opt = dataclasses.replace(opt, sequential_object_scale_factor=4.0)
    chained = learning_rates(opt, like, object_factors=sequential_object_factors(opt))
    assert float(chained.object_scale) == 4.0 * opt.lr_object_scale
    assert float(chained.object_rotation) == opt.lr_object_rotation
    assert float(chained.object_translation) == opt.lr_object_translation
    # The online window scales all three of the object's rates.
    online = learning_rates(opt, like, object_factors=(3.0, 3.0, 3.0))
    assert float(online.object_translation) == 3.0 * opt.lr_object_translation


def test_windows_see_the_filtered_contact_flags(tmp_path, config):
    """One-frame contact flickers in contact.json reach no window with the default filter
    (a 3-frame running median) and every window with ``terms.contact_filter = 1``."""
    import json

    from grag_jax.stages import filter_contact

    seq = write_example_sequence(tmp_path / "flicker", num_frames=17, width=64, height=48, seed=0)
    raw = np.zeros(17, np.float32)
    raw[2] = 1.0  # an isolated false contact
    raw[5:14] = 1.0  # the grasp
    raw[9] = 0.0  # a one-frame dropout inside it
    (seq / "contact.json").write_text(json.dumps({"flags": raw.tolist()}))
    expected = {1: raw, 3: filter_contact(raw, 3)}
    assert expected[3][2] == 0.0 and expected[3][9] == 1.0
    for width, flags in expected.items():
        cfg = config.replace(**{"terms.contact_filter": width})
        tracker = SequenceTracker(seq, None, cfg, mode="parallel")
        try:
            for k in range(tracker.num_windows):
                sl = tracker.window_slice(k)
                got = np.asarray(tracker.task(k, from_init=True).data.contact)[: sl.stop - sl.start]
                np.testing.assert_array_equal(got, flags[sl])
        finally:
            tracker.release()
