"""Speed of seeing a result: viewer start, overlay video and Rerun recording, as JSON on stdout.

    python benchmarks/bench_viewer.py [--frames 100] [--width 320] [--height 240]
                                      [--result OUT] [--seq SEQ] [--pictures docs/img]

Without ``--result`` a synthetic sequence is generated (not timed) and its initialisation is
viewed as the result (the same work as a tracked result: every frame's hand is posed).

* viewer start: ``grag-jax view`` in a fresh process, from launch to the printed URL and to
  "ready" (scene built, every layer posed), first with an empty compilation cache (cold: the
  hand forward pass compiles) and then again with it (warm, a user's later starts);
* overlay video: ``write_overlay_video`` on every frame (two panels, init and result), as
  seconds per 100 frames, scene loading timed apart;
* Rerun recording: ``write_recording`` of all layers.

With ``--pictures DIR`` it also writes the README's pictures: ``viewer.png`` (headless
Chromium's screenshot of the viewer) and ``overlay_frame.png`` (one frame of the video).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _viewer_start(result: Path, seq: Path, cache: Path) -> dict:
    """Seconds from launching ``grag-jax view`` to its URL line and to its ready line."""
    env = dict(os.environ, XDG_CACHE_HOME=str(cache))
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    cmd = [sys.executable, "-m", "grag_jax", "view", str(result), "--seq", str(seq)]
    cmd += ["--port", str(_free_port()), "--exit-after", "0"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
    )
    times = {}
    for line in proc.stdout:
        now = time.perf_counter() - t0
        if line.startswith("viewer: http"):
            times["url_s"] = round(now, 3)
        elif line.startswith("ready in"):
            times["ready_s"] = round(now, 3)
    proc.wait()
    if proc.returncode != 0 or len(times) != 2:
        raise RuntimeError(f"grag-jax view failed (exit {proc.returncode})")
    return times


def _screenshot(result: Path, seq: Path, png: Path) -> None:
    """Headless Chromium's screenshot of the viewer at the middle frame (256-colour PNG)."""
    from PIL import Image

    from grag_jax.viewer import HeadlessChromium, ViewerApp, load_scene, start_server

    server = start_server("127.0.0.1", _free_port())
    app = ViewerApp(load_scene([result], seq), server)
    app.slider.value = app.scene.num_frames // 2
    try:
        with HeadlessChromium(f"http://127.0.0.1:{server.get_port()}", width=960, height=600) as b:
            deadline = time.monotonic() + 60
            while not server.get_clients():
                if time.monotonic() > deadline:
                    raise RuntimeError("the page never connected to the viewer")
                time.sleep(0.2)
            b.settle()
            b.hide_toasts()
            shot = b.settle()
    finally:
        app.close()
    Image.fromarray(shot).quantize(256).save(png, optimize=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=100, help="frames of the generated sequence")
    parser.add_argument("--width", type=int, default=320, help="image width (generated)")
    parser.add_argument("--height", type=int, default=240, help="image height (generated)")
    parser.add_argument("--result", type=Path, default=None, help="a result folder to view")
    parser.add_argument("--seq", type=Path, default=None, help="its sequence (with --result)")
    parser.add_argument("--pictures", type=Path, default=None, help="write the README pictures")
    args = parser.parse_args(argv)

    from PIL import Image

    from grag_jax.evaluation import result_from_initialisation, save_result
    from grag_jax.synth import SynthConfig, generate_sequence
    from grag_jax.viewer import load_scene, overlay_frame, write_overlay_video, write_recording

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.result is None:
            seq = generate_sequence(
                SynthConfig(num_frames=args.frames, width=args.width, height=args.height),
                tmp / "sequence",
            )
            result = tmp / "init_as_result"
            save_result(result, result_from_initialisation(seq))
        else:
            result, seq = args.result, args.seq
        cold = _viewer_start(result, seq, tmp / "cache")
        warm = _viewer_start(result, seq, tmp / "cache")

        t = time.perf_counter()
        scene = load_scene([result], seq, with_gt=False, with_metrics=False)
        t_load = time.perf_counter() - t
        n = scene.num_frames
        t = time.perf_counter()
        video = write_overlay_video(scene, tmp / "overlay.mp4", progress=False)
        t_video = time.perf_counter() - t
        t = time.perf_counter()
        write_recording(
            load_scene([result], seq, with_metrics=False), tmp / "out.rrd", progress=False
        )
        t_rrd = time.perf_counter() - t
        meta = scene.sequence.meta
        report = {
            "benchmark": "viewer",
            "frames": n,
            "image": f"{meta.width}x{meta.height}",
            "layers": [la.name for la in scene.layers],
            "viewer_start_cold": {**cold, "note": "empty compilation cache"},
            "viewer_start_warm": {**warm, "note": "compilation cache filled by the cold start"},
            "video_scene_load_s": round(t_load, 3),
            "video_s_per_100_frames": round(100.0 * t_video / n, 2),
            "video_panels": 2,
            "video_bytes": video.stat().st_size,
            "rrd_s_per_100_frames": round(100.0 * t_rrd / n, 2),
            "rrd_bytes": (tmp / "out.rrd").stat().st_size,
        }
        if args.pictures is not None:
            args.pictures.mkdir(parents=True, exist_ok=True)
            _screenshot(result, seq, args.pictures / "viewer.png")
            panels = [la for la in scene.layers if la.kind == "init"]
            panels += [la for la in scene.layers if la.kind == "result"]
            frame = overlay_frame(scene, n // 2, panels)
            Image.fromarray(frame).quantize(256).save(args.pictures / "overlay_frame.png")
            report["pictures"] = [
                str(args.pictures / p) for p in ("viewer.png", "overlay_frame.png")
            ]
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
