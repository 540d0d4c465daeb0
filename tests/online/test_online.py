"""Online tracking: equals the window solver on the same windows, one compile, drops, CLI."""

import dataclasses
import json
import threading
import time

import jax.numpy as jnp
import numpy as np
import pytest

from grag_jax.config import load_config
from grag_jax.formats import open_sequence, write_example_sequence
from grag_jax.geometry import so3_exp, so3_log
from grag_jax.objective import WindowVariables, preprocess_window, window_parameters
from grag_jax.online import (
    FrameError,
    OnlineTracker,
    StreamWriter,
    sequence_frames,
    sequence_info,
    track_online,
)
from grag_jax.runtime import count_traces
from grag_jax.tracker import (
    ScaleBounds,
    WindowTask,
    load_sequence_models,
    loss_weights,
    objective_config,
    solve_tasks,
    stack_tasks,
    window_status,
)

W, STEPS, FRAMES = 8, 4, 11
# Small everything so that one compile serves the module (shapes are what compiles); the
# window problem is that of tests/tracker (8 frames, 4 steps, cell 8), so the two share it.
OVERRIDES = [
    f"online.window={W}",
    f"online.steps={STEPS}",
    "online.neighbour_cell=8",
    "online.first_frame_solves=2",
    "sog.num_object_gaussians=64",
    "sog.max_image_gaussians=64",
    "sog.num_neighbours=8",
]
KEYS = ("object_R", "object_t", "hand_pose", "hand_global_orient", "hand_transl")


@pytest.fixture(scope="module")
def config():
    return load_config(overrides=OVERRIDES)


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    """The example sequence, its last frame's upstream object and hand 2 cm off: an error
    that the stream's last push does not finish correcting (`OnlineTracker.finish` does)."""
    root = tmp_path_factory.mktemp("online")
    seq = write_example_sequence(root / "seq", num_frames=FRAMES, width=64, height=48, seed=3)
    init = dict(np.load(seq / "init.npz"))
    for key in ("object_t", "hand_transl"):
        init[key][-1] += [0.02, 0.0, 0.0]
    np.savez(seq / "init.npz", **init)
    return seq


@pytest.fixture(scope="module")
def replay(sequence, config):
    """The stream's results, the traces of the stream (and its finish) after the warm-up,
    and the whole stream's state before and after `OnlineTracker.finish`."""
    tracker = OnlineTracker(config, **sequence_info(sequence).tracker_kwargs())
    tracker.warm_up()
    with count_traces() as traces:
        results = list(tracker.run(sequence_frames(sequence)))
    before = tracker.state()
    with count_traces() as finish_traces:
        tracker.finish()
    traces.update(finish_traces)
    return tracker, results, traces, (before, tracker.state())


def _warm_start(prev: dict, prev_up: dict, up: dict) -> dict:
    """The online warm start (the offline sequential one, plus the articulation offset),
    written out independently of the online code."""
    d_rot = prev["object_R"] @ prev_up["object_R"].T
    r = lambda v: np.asarray(so3_exp(np.asarray(v)))
    d_hand = r(prev["hand_global_orient"]) @ r(prev_up["hand_global_orient"]).T
    return {
        "object_R": d_rot @ up["object_R"],
        "object_t": up["object_t"] + prev["object_t"] - prev_up["object_t"],
        "hand_pose": up["hand_pose"] + prev["hand_pose"] - prev_up["hand_pose"],
        "hand_global_orient": np.asarray(so3_log(d_hand @ r(up["hand_global_orient"]))),
        "hand_transl": up["hand_transl"] + prev["hand_transl"] - prev_up["hand_transl"],
    }


def test_online_equals_the_window_solver_on_the_same_windows(sequence, config, replay):
    """Each push is one solve of the offline window problem: rebuild every window from the
    folder (whole-window preprocessing, offline models) and solve it directly."""
    _, results, _, (_, finished) = replay
    reader = open_sequence(sequence)
    init = reader.init()
    models = load_sequence_models(reader, config)
    # The online window's solver: its steps per push, the object's rates times the factor.
    solver_config = config.replace(**{"window.steps": STEPS})
    factors = (config.online.object_lr_factor,) * 3
    f64 = lambda v: jnp.asarray(v, jnp.float64)  # not weakly typed, as the tracker's bounds
    bounds = ScaleBounds.around(f64(init.object_scale), f64(init.hand_scale), config.optimizer)
    q = config.quadtree
    up = lambda i: {k: np.asarray(getattr(init, k)[i]) for k in KEYS}
    scales = (init.object_scale, init.hand_scale, 1.0)  # the depth map starts metric
    estimate: dict[int, dict] = {}

    def solve(idx):
        """One solve of the window of frames ``idx`` from their estimates; updates them."""
        nonlocal scales
        extra = W - len(idx)
        start = idx[0]
        pad = lambda a, extra=extra: np.concatenate([a, np.repeat(a[-1:], extra, 0)])
        est = {k: pad(np.stack([estimate[i][k] for i in idx])) for k in KEYS}
        data = preprocess_window(
            reader.frames(start, len(idx)),
            est["object_R"][: len(idx)],
            est["hand_global_orient"][: len(idx)],
            window_length=W,
            frozen=np.arange(len(idx)) == 0 if len(idx) == W else None,
            max_image_gaussians=config.sog.max_image_gaussians,
            num_neighbours=config.sog.num_neighbours,
            neighbour_cell=config.online.neighbour_cell,
            colour_space=config.sog.colour_space,
            quadtree_kwargs=dict(
                max_depth=q.max_depth,
                variance_threshold=q.variance_threshold,
                min_cell=q.min_cell,
                padding=q.padding,
                min_valid_ratio=q.min_valid_ratio,
            ),
            dtype=np.float64,
        )
        task = WindowTask(
            y0=WindowVariables.initial(
                est["object_t"],
                scales[0],
                est["hand_pose"],
                est["hand_transl"],
                scales[1],
                depth_scale=scales[2],
            ),
            data=data,
            object_sog=models.object_sog,
            object_shape=models.object_shape,
            hand_betas=models.hand_betas,
            bounds=bounds,
        )
        y, _ = solve_tasks(
            stack_tasks([task], 1),
            models.hand,
            loss_weights(config),
            solver_config,
            objective_config(config),
            object_lr_factors=factors,
        )
        y = type(y)(
            *(
                np.asarray(leaf)[0]
                for leaf in (
                    y.object_rotation,
                    y.object_translation,
                    y.object_scale,
                    y.hand_pose,
                    y.hand_orient,
                    y.hand_translation,
                    y.hand_scale,
                    y.depth_scale,
                )
            )
        )
        params = window_parameters(y, data.object_rotation_ref, data.hand_orient_ref)
        scales = (params["object_scale"], params["hand_scale"], params["depth_scale"])
        for j, i in enumerate(idx):
            estimate[i] = {k: params[k][j] for k in KEYS}
        return params

    for p, result in enumerate(results):
        if p == 0:
            estimate[0] = up(0)
        else:
            estimate[p] = _warm_start(estimate[p - 1], up(p - 1), up(p))
        idx = list(range(max(0, p - W + 1), p + 1))
        # The stream's first frame is solved first_frame_solves times, each from the last.
        for _ in range(config.online.first_frame_solves if p == 0 else 1):
            params = solve(idx)
        assert list(result.window_indices) == idx
        for k in KEYS:
            np.testing.assert_allclose(result.window[k], params[k][: len(idx)], atol=1e-9)
        np.testing.assert_allclose(result.object_t, params["object_t"][len(idx) - 1], atol=1e-9)
        assert result.object_scale == pytest.approx(scales[0], abs=1e-12)
    # finish(): W - 2 more solves of the last window, whose frames then all had W - 1.
    for _ in range(W - 2):
        solve(idx)
    for k in KEYS:
        np.testing.assert_allclose(
            getattr(finished, k), np.stack([estimate[i][k] for i in range(FRAMES)]), atol=1e-9
        )
    # The stream moved the poses (the comparison is not of two no-ops) ...
    assert not np.allclose(results[-1].object_t, init.object_t[FRAMES - 1], atol=1e-7)
    # ... and a frozen frame leaves the window as the push before left it.
    np.testing.assert_array_equal(
        results[W].window["object_t"][0], results[W - 1].window["object_t"][1]
    )


def test_one_compile_for_the_whole_stream(sequence, config, replay):
    tracker, results, traces, (before, after) = replay
    # The warm-up compiled everything; the stream, its start and finish included, reuses it.
    assert not traces, f"retraced: {dict(traces)}"
    assert [len(r.window_indices) for r in results] == [1, 2, 3, 4, 5, 6, 7, 8, 8, 8, 8]
    # Another stream, other values (weights, learning rates, data): still no retrace.
    other = config.replace(**{"weights.depth": 10.0, "optimizer.lr_object_translation": 1e-2})
    second = OnlineTracker(other, **sequence_info(sequence).tracker_kwargs())
    with count_traces() as traces:
        list(second.run(sequence_frames(sequence, 2, 12)))
    assert not traces, f"retraced: {dict(traces)}"
    state = tracker.state()
    assert state.object_t.shape == (FRAMES, 3) and state.joints3d.shape == (FRAMES, 21, 3)
    # One history per solve: the first frame's two, one per later frame, W - 2 at the finish.
    assert tracker.loss_history.shape == (FRAMES + 1 + W - 2, STEPS)
    assert list(tracker.window_starts) == [0] * 9 + [1, 2, 3] + [3] * (W - 2)
    # The finish solved the last window's frames again (its frozen oldest and the frames
    # that left before it are as they were). Each solve keeps its best iterate, its start
    # where no step lowered the loss (`window_status`): the frames moved exactly when one
    # of the finish's solves improved on its start. (On this 64x48 stream, 4 steps a solve,
    # the first steps can overshoot, so which of the two happens is not fixed here.)
    last = slice(FRAMES - W + 1, FRAMES)
    improved = [window_status(h) == "improved" for h in tracker.loss_history[-(W - 2) :]]
    for k in ("object_t", "hand_pose"):
        np.testing.assert_array_equal(
            getattr(after, k)[: last.start], getattr(before, k)[: last.start]
        )
        moved = not np.allclose(getattr(after, k)[last], getattr(before, k)[last], atol=1e-9)
        assert moved == any(improved), (k, improved)


def test_drops_and_resumes_with_a_status_per_frame(sequence, config):
    frames = list(sequence_frames(sequence))
    drop = lambda f, **kw: dataclasses.replace(f, **kw)
    frames[3] = drop(frames[3], object_mask=None, hand_mask=None)
    frames[4] = drop(frames[4], depth=None)
    frames[5] = drop(
        frames[5], rgb=None, object_mask=None, hand_mask=None, depth=None, joints2d=None
    )
    frames[6] = drop(frames[6], rgb=np.zeros((10, 10, 3), np.uint8))  # unusable: wrong size
    tracker = OnlineTracker(config, **sequence_info(sequence).tracker_kwargs())
    errors = []
    with count_traces() as traces:
        results = list(tracker.run(frames, on_error=lambda pos, err: errors.append((pos, err))))
    assert not traces["_solve_single"], f"retraced: {dict(traces)}"
    got = {r.index: (r.status, r.missing) for r in results}
    assert got[2] == ("ok", ())
    assert got[3] == ("partial", ("object_mask", "hand_mask"))
    assert got[4] == ("partial", ("depth",))
    assert got[5] == ("predicted", ("rgb", "object_mask", "hand_mask", "depth", "joints2d"))
    assert 6 not in got and got[7] == ("ok", ()) and got[8] == ("ok", ())
    assert len(errors) == 1 and errors[0][0] == 6 and isinstance(errors[0][1], FrameError)
    assert "frame 6: field 'rgb' must have shape (48, 64, 3)" in str(errors[0][1])
    for r in results:
        assert np.all(np.isfinite(r.object_t)) and np.all(np.isfinite(r.joints3d))
        assert np.all(np.isfinite(r.loss))
    # A frame without a camera cannot be posed: one clear line, before any compute.
    with pytest.raises(FrameError, match="frame 0: field 'K' is missing"):
        tracker.prepare(dataclasses.replace(frames[0], K=None))


def test_track_online_command_and_follow(sequence, config, replay, tmp_path, capsys):
    from grag_jax.cli import main
    from grag_jax.evaluation import load_result

    _, results, _, _ = replay
    out = tmp_path / "cli"
    args = ["track", "--online", str(sequence), "--out", str(out), "--quiet"]
    assert main([*args, *[a for o in OVERRIDES for a in ("--set", o)]]) == 0
    lines = [json.loads(s) for s in (out / "online.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in lines] == list(range(FRAMES))
    assert {"object_R", "object_t", "hand_pose", "joints3d", "latency_s", "status"} <= set(lines[0])
    np.testing.assert_allclose(lines[-1]["object_t"], results[-1].object_t, atol=1e-6)
    loaded = load_result(out)
    assert loaded.num_frames == FRAMES
    assert load_result(out / "causal").num_frames == FRAMES
    assert "frames online" in capsys.readouterr().out

    # --follow: another thread writes a stream folder frame by frame while it is tracked.
    info = sequence_info(sequence)
    stream = tmp_path / "stream"

    def writer():
        w = StreamWriter(stream, info, info.asset)
        for frame in sequence_frames(sequence):
            time.sleep(0.02)
            w.write_frame(frame)
        w.close()

    thread = threading.Thread(target=writer)
    thread.start()
    followed = []
    track_online(
        stream,
        tmp_path / "follow",
        config,
        follow=True,
        idle_timeout_s=20,
        on_frame=followed.append,
    )
    thread.join()
    assert [r.index for r in followed] == list(range(FRAMES))
    for a, b in zip(followed, results, strict=True):
        np.testing.assert_allclose(a.object_t, b.object_t, atol=1e-9)
        np.testing.assert_allclose(a.hand_pose, b.hand_pose, atol=1e-9)


def test_replay_of_a_folder_with_a_missing_mask_file(sequence, tmp_path, capsys):
    """A missing per-frame image is that frame's missing observation, not a refused folder;
    any other problem of the folder still stops the run before any compute."""
    import shutil

    from grag_jax.cli import main

    seq = shutil.copytree(sequence, tmp_path / "seq")
    (seq / "masks" / "object" / "000004.png").unlink()
    sets = [a for o in OVERRIDES for a in ("--set", o)]
    assert main(["track", "--online", str(seq), "--out", str(tmp_path / "o"), *sets]) == 0
    lines = [json.loads(s) for s in (tmp_path / "o" / "online.jsonl").read_text().splitlines()]
    assert [r["status"] for r in lines].count("ok") == FRAMES - 1
    assert lines[4]["status"] == "partial" and lines[4]["missing"] == ["object_mask"]
    assert "frame 4:" in capsys.readouterr().out
    (seq / "cameras.npz").unlink()
    assert main(["track", "--online", str(seq), "--out", str(tmp_path / "p"), *sets]) == 1
    assert "cameras.npz" in capsys.readouterr().out
    assert not (tmp_path / "p").exists()
