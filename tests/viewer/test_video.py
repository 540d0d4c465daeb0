"""The overlay video decoded back, the Rerun recording, and the two commands' error lines."""

from __future__ import annotations

import numpy as np
import pytest

from grag_jax.cli import main

av = pytest.importorskip("av", reason="the viewer extra (PyAV) is not installed")


def test_overlay_video_decodes_with_hand_drawn_over_input(small_result, tmp_path, capsys):
    from grag_jax.formats import read_meta
    from grag_jax.viewer import load_scene, overlay_panel

    seq, res = small_result
    meta = read_meta(seq)
    NUM_FRAMES, WIDTH, HEIGHT = meta.num_frames, meta.width, meta.height
    out = tmp_path / "overlay.mp4"
    assert main(["video", str(res), "--seq", str(seq), "--out", str(out), "--quiet"]) == 0
    assert "wrote" in capsys.readouterr().out and not list(tmp_path.glob(".*partial*"))
    data = out.read_bytes()
    assert 0 < data.find(b"moov") < data.find(b"mdat")  # faststart: plays while loading
    with av.open(str(out)) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264" and stream.codec_context.pix_fmt == "yuv420p"
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    assert len(frames) == NUM_FRAMES
    assert frames[0].shape == (HEIGHT, 2 * WIDTH, 3)  # init | tracked
    scene = load_scene([res], seq, with_gt=False, with_metrics=False)
    tracked = scene.layer("tracked")
    seen = 0
    for i in range(NUM_FRAMES):
        rgb = scene.frame_rgb(i)
        _, label = overlay_panel(scene, tracked, i, rgb)
        hand = label == 1
        if hand.sum() < 50:  # the hand reaches in from outside the picture
            continue
        seen += 1
        panel = frames[i][:, WIDTH:].astype(int)
        diff = np.abs(panel - rgb).max(axis=-1)
        # Where the hand is drawn the video differs from the input; elsewhere (away from the
        # caption and the drawn object) it is the input up to compression.
        assert diff[hand].mean() > 25
        clear = (label == 0) & (np.arange(HEIGHT)[:, None] > 20)
        assert np.median(diff[clear]) < 8
    assert seen >= 2


def test_rerun_recording(small_result, tmp_path, capsys, monkeypatch):
    rr = pytest.importorskip("rerun", reason="the viewer extra (rerun-sdk) is not installed")
    seq, res = small_result
    logged: dict[str, list] = {}
    log = rr.RecordingStream.log

    def spy(self, path, entity, *args, **kwargs):
        logged.setdefault(path, []).append(type(entity).__name__)
        return log(self, path, entity, *args, **kwargs)

    monkeypatch.setattr(rr.RecordingStream, "log", spy)
    out = tmp_path / "out.rrd"
    assert main(["view", str(res), "--rrd", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    data = out.read_bytes()
    assert data[:4] == b"RRF2" and len(data) > 50_000
    assert not list(tmp_path.glob(".*partial*"))
    n = 6
    assert logged["world/camera"] == ["Transform3D"] * n
    assert logged["world/camera/image"] == ["Pinhole", "EncodedImage"] * n
    for key in ("tracked", "init", "ground_truth"):
        assert logged[f"world/{key}/hand"] == ["Mesh3D"] * n
        assert logged[f"world/{key}/joints"] == ["Points3D"] * n
        assert logged[f"world/{key}/object"] == ["Transform3D"] * n
        assert logged[f"world/{key}/object/splats"] == ["Ellipsoids3D"]
    for metric in ("window_loss", "cd_h_sq_cm2", "rot_err_deg", "trans_err_mm"):
        assert logged[f"metrics/{metric}/tracked"] == ["Scalars"] * n


def test_commands_report_bad_input_in_one_line(small_result, tmp_path, capsys):
    seq, _ = small_result
    missing = tmp_path / "missing"
    assert main(["video", str(missing), "--seq", str(seq), "--out", str(tmp_path / "o.mp4")]) == 1
    assert main(["view", str(missing), "--rrd", str(tmp_path / "o.rrd")]) == 1
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and all("missing" in ln and "result.npz" in ln for ln in lines)
    assert not (tmp_path / "o.mp4").exists() and not (tmp_path / "o.rrd").exists()
