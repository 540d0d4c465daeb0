"""Run the online tracker over a folder and write its outputs as they become ready.

``OUT/online.jsonl`` gets one JSON line per frame the moment its result exists (pose, hand,
status, latency; flushed), so another process can read it live. At the end of the stream
``OUT/result.npz`` (and ``result.json``, ``config.toml``) is written exactly as the offline
tracker writes it, holding each frame's latest revision, so ``grag-jax eval`` and anything
else that reads ``result.npz`` work unchanged. ``OUT/causal/`` holds the same for the
estimate each frame had when it was the newest (what a live consumer saw).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..config import GragConfig
from ..tracker import SequenceResult, write_result
from ._frame import FrameError
from ._sources import STREAM_FILE, follow_stream, read_stream_info, sequence_frames, sequence_info
from ._tracker import FrameResult, OnlineTracker

__all__ = ["ONLINE_FILE", "track_online"]

#: The per-frame JSON lines of ``track --online``, in the output folder.
ONLINE_FILE = "online.jsonl"


def _source(source: Path, follow: bool, idle_timeout_s: float):
    """(stream info, frame iterator) of a sequence folder or a stream folder."""
    if (source / STREAM_FILE).is_file() or (follow and not (source / "meta.json").is_file()):
        waited = time.monotonic()
        while follow and not (source / STREAM_FILE).is_file():
            if time.monotonic() - waited > idle_timeout_s:
                raise TimeoutError(
                    f"{source / STREAM_FILE}: not written after {idle_timeout_s:g} s"
                )
            time.sleep(0.05)
        info = read_stream_info(source)
        return info, follow_stream(source, follow=follow, idle_timeout_s=idle_timeout_s)
    if follow:
        raise ValueError(
            f"{source}: --follow reads a stream folder (stream.json, frames/*.npz; "
            "docs/ONLINE.md); a sequence folder is complete, replay it without --follow"
        )
    return sequence_info(source), sequence_frames(source)


def track_online(
    source: str | Path,
    out: str | Path,
    config: GragConfig,
    *,
    follow: bool = False,
    idle_timeout_s: float = 30.0,
    on_frame: Callable[[FrameResult], None] | None = None,
    on_error: Callable[[int, Exception], None] | None = None,
) -> dict:
    """Track ``source`` (a sequence folder, or a stream folder, followed while written).

    Returns the run's summary (frames, statuses, latency percentiles, compile time), also
    stored in ``OUT/result.json``. An unusable frame is reported through ``on_error`` and
    logged as status ``"error"``; the stream continues.
    """
    source, out = Path(source), Path(out)
    info, frames = _source(source, follow, idle_timeout_s)
    tracker = OnlineTracker(config, **info.tracker_kwargs())
    compile_s = tracker.warm_up()
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / ONLINE_FILE
    results: list[FrameResult] = []
    errors: list[dict] = []
    ready: list[float] = []  # when each frame's result was out
    t0 = time.perf_counter()
    with open(log_path, "w") as log:

        def write(record: dict) -> None:
            log.write(json.dumps(record) + "\n")
            log.flush()

        def error(count: int, err: Exception) -> None:
            errors.append({"stream_position": count, "status": "error", "error": str(err)})
            write(errors[-1])
            if on_error is not None:
                on_error(count, err)

        for result in tracker.run(frames, on_error=error):
            write(result.to_json())
            results.append(result)
            ready.append(time.perf_counter())
            if on_frame is not None:
                on_frame(result)
    wall = time.perf_counter() - t0
    if not results:
        raise FrameError(f"{source}: no usable frame")
    t_finish = time.perf_counter()
    tracker.finish()
    summary = _summary(results, errors, wall, ready)
    summary["timings"]["finish_seconds"] = time.perf_counter() - t_finish
    summary["timings"]["compile_seconds"] = compile_s
    extra = {"sequence": str(source.resolve()), "mode": "online", **summary}
    state = tracker.state()
    write_result(
        out,
        SequenceResult(
            state,
            tracker.loss_history,
            tracker.window_starts,
            summary["timings"],
            depth_scale=tracker.depth_scale,
        ),
        config,
        extra=extra,
    )
    causal = tracker.state(causal=True)
    write_result(
        out / "causal",
        SequenceResult(
            causal,
            tracker.loss_history,
            tracker.window_starts,
            summary["timings"],
            depth_scale=tracker.depth_scale,
        ),
        config,
        extra={**extra, "estimate": "causal"},
    )
    return summary


def _summary(
    results: list[FrameResult], errors: list[dict], wall: float, ready: list[float]
) -> dict:
    # The tracker was warmed up (compiled) before the stream: every frame is steady state.
    steady = np.asarray([r.latency_s for r in results])
    statuses: dict[str, int] = {}
    for r in results:
        statuses[r.status] = statuses.get(r.status, 0) + 1
    if errors:
        statuses["error"] = len(errors)
    ms = lambda q: float(np.percentile(steady, q) * 1e3)
    return {
        "frames": len(results),
        "statuses": statuses,
        "timings": {
            "total_seconds": wall,
            "latency_ms_p50": ms(50),
            "latency_ms_p95": ms(95),
            "latency_ms_max": float(steady.max() * 1e3),
            "frames_per_second": len(results) / max(wall, 1e-9),
            # The stream's rate once its first frame (solved first_frame_solves times) is out.
            "frames_per_second_after_first": (len(ready) - 1) / max(ready[-1] - ready[0], 1e-9),
            "first_frame_latency_ms": results[0].latency_s * 1e3,
        },
    }
