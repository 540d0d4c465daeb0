"""Peak resident memory of iterating every Stage 3 window of a long sequence on disk.

Writes a synthetic example sequence (default 2,000 frames at 640x480) in a child process,
then iterates all windows (8 frames, stride 7: RGB, both masks, depth, cameras, joints,
contact) in a fresh child process and reports that process's peak resident set size and,
on Linux, its resident set at the end; with ``--track`` also after each window solve
beyond the first (``steady_first_rss_mib`` after the second solve, ``steady_peak_rss_mib``
the largest): the peak includes the compile's transient heap, the steady figures are what a
sequence's length can add to. The claim under test: memory is bounded by the window, not by
the sequence length.

With ``--track`` the second child *tracks* the whole sequence (sequential mode, results
written to disk) instead of only reading it, with ``--steps`` AdamW steps per window (default
2: the memory of a window does not depend on its step count, and the paper's 100 steps would
take hours for 10,000 frames on a CPU) and its peak resident memory is the figure.

    python benchmarks/bench_memory.py [--frames 2000] [--width 640] [--height 480] [--dir DIR]
        [--track [--steps 2]]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: The child's resident set now (Linux: /proc/self/statm), None elsewhere: what tracking
#: holds at the end, while the peak also counts the compile's transient heap.
_RESIDENT = r"""
import resource


def resident_mib():
    try:
        with open("/proc/self/statm") as handle:
            return int(handle.read().split()[1]) * resource.getpagesize() / 2**20
    except OSError:
        return None
"""

_ITERATE = r"""
import json, resource, sys, time
from grag_jax.formats import open_sequence
start = time.perf_counter()
reader = open_sequence(sys.argv[1])
windows = 0
pixels = 0
for _, batch in reader.windows(8, 7):
    windows += 1
    pixels += int(batch.object_mask.sum())
elapsed = time.perf_counter() - start
peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"windows": windows, "seconds": elapsed, "peak_rss_mib": peak_kib / 1024,
                  "final_rss_mib": resident_mib()}))
"""


_TRACK = r"""
import json, resource, sys, time
from grag_jax.config import load_config
from grag_jax.tracker import track_sequence
start = time.perf_counter()
config = load_config(overrides=[f"window.steps={int(sys.argv[3])}"])
after_solves = []
result = track_sequence(
    sys.argv[1], sys.argv[2], config,
    progress=lambda done, total, loss: after_solves.append(resident_mib()),
)
elapsed = time.perf_counter() - start
peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
steady = after_solves[1:]
print(json.dumps({"windows": int(result.loss_history.shape[0]), "seconds": elapsed,
                  "peak_rss_mib": peak_kib / 1024, "final_rss_mib": resident_mib(),
                  "steady_peak_rss_mib": max(steady) if steady and None not in steady else None,
                  "steady_first_rss_mib": steady[0] if steady else None}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument(
        "--dir", type=Path, default=None, help="where to write (default: a temp dir)"
    )
    parser.add_argument("--track", action="store_true", help="track the sequence, not only read it")
    parser.add_argument("--steps", type=int, default=2, help="AdamW steps per window (--track)")
    parser.add_argument("--limit-mib", type=float, default=None, help="pass/fail limit")
    args = parser.parse_args()
    limit = args.limit_mib or (2048.0 if args.track else 1024.0)
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        root = Path(tmp) / "long_sequence"
        start = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-c",
                "import sys; from grag_jax.formats import write_example_sequence as w; "
                "w(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]))",
                str(root),
                str(args.frames),
                str(args.width),
                str(args.height),
            ],
            check=True,
        )
        write_s = time.perf_counter() - start
        if args.track:
            out_dir = str(Path(tmp) / "out")
            command = [
                sys.executable,
                "-c",
                _RESIDENT + _TRACK,
                str(root),
                out_dir,
                str(args.steps),
            ]
        else:
            command = [sys.executable, "-c", _RESIDENT + _ITERATE, str(root)]
        out = subprocess.run(command, check=True, capture_output=True, text=True)
        result = json.loads(out.stdout.strip().splitlines()[-1])
    frame_mib = args.width * args.height * (3 + 1 + 1 + 4) / 2**20
    print(
        json.dumps(
            {
                "benchmark": "tracking_memory" if args.track else "window_iteration_memory",
                "units": {"seconds": "s", "memory": "MiB"},
                "frames": args.frames,
                "image_size": [args.width, args.height],
                "windows": result["windows"],
                "steps_per_window": args.steps if args.track else None,
                "write_seconds": round(write_s, 2),
                ("track_seconds" if args.track else "iterate_seconds"): round(result["seconds"], 2),
                "peak_rss_mib": round(result["peak_rss_mib"], 1),
                **{
                    key: None if result.get(key) is None else round(result[key], 1)
                    for key in ("final_rss_mib", "steady_first_rss_mib", "steady_peak_rss_mib")
                },
                "whole_sequence_decoded_mib": round(frame_mib * args.frames, 1),
                "limit_mib": limit,
                "under_limit": result["peak_rss_mib"] < limit,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
