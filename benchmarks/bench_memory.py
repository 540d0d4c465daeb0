"""Peak resident memory of iterating every Stage 3 window of a long sequence on disk.

Writes a synthetic example sequence (default 2,000 frames at 640x480) in a child process,
then iterates all windows (8 frames, stride 7: RGB, both masks, depth, cameras, joints,
contact) in a fresh child process and reports that process's peak resident set size.
The claim under test: memory is bounded by the window, not by the sequence length.

    python benchmarks/bench_memory.py [--frames 2000] [--width 640] [--height 480] [--dir DIR]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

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
print(json.dumps({"windows": windows, "seconds": elapsed, "peak_rss_mib": peak_kib / 1024}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument(
        "--dir", type=Path, default=None, help="where to write (default: a temp dir)"
    )
    args = parser.parse_args()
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
        out = subprocess.run(
            [sys.executable, "-c", _ITERATE, str(root)], check=True, capture_output=True, text=True
        )
        result = json.loads(out.stdout)
    frame_mib = args.width * args.height * (3 + 1 + 1 + 4) / 2**20
    print(
        json.dumps(
            {
                "benchmark": "window_iteration_memory",
                "frames": args.frames,
                "image_size": [args.width, args.height],
                "windows": result["windows"],
                "write_seconds": round(write_s, 2),
                "iterate_seconds": round(result["seconds"], 2),
                "peak_rss_mib": round(result["peak_rss_mib"], 1),
                "whole_sequence_decoded_mib": round(frame_mib * args.frames, 1),
                "limit_mib": 1024,
                "under_limit": result["peak_rss_mib"] < 1024,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
