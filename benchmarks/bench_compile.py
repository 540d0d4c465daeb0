"""Compile time of `grag-jax track` on a first run and on a rerun with the compilation cache.

    python benchmarks/bench_compile.py [--frames 20] [--width 320] [--height 240]
        [--mode parallel|sequential] [--cpu-devices N] [--dir DIR] [--runs 2]

Generates (once, into DIR) a synthetic sequence and runs `grag-jax track` on it ``--runs``
times, each in a fresh process, all sharing one compilation cache that starts empty. For each
run it prints, from the run's `result.json`: the first window's solve (tracing, compiling and
solving), a steady window's solve, their difference (the compile wait), the whole track and
the process's wall time (imports and start-up included), and the cache's size after the run.
JSON on stdout; seconds and MiB.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _folder_mib(folder: Path) -> float:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) / 2**20


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=240)
    parser.add_argument("--object", default="printed_box")
    parser.add_argument("--mode", default="parallel", choices=("sequential", "parallel"))
    parser.add_argument("--cpu-devices", type=int, default=1)
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--dir", type=Path, default=ROOT / "bench_output" / "compile")
    args = parser.parse_args(argv)

    from bench_track import bench_sequence

    seq = bench_sequence(args.dir, args.object, args.frames, args.width, args.height)
    work = Path(tempfile.mkdtemp(prefix="bench-compile-"))
    cache = work / "cache"
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    runs = []
    try:
        for run in range(args.runs):
            out = work / f"out{run}"
            command = [
                sys.executable, "-m", "grag_jax", "track", str(seq), "--out", str(out),
                "--mode", args.mode, "--cpu-devices", str(args.cpu_devices),
                "--compile-cache", str(cache), "--quiet",
            ]  # fmt: skip
            start = time.perf_counter()
            done = subprocess.run(command, env=env, capture_output=True, text=True)
            wall = time.perf_counter() - start
            if done.returncode != 0:
                print(done.stdout + done.stderr, file=sys.stderr)
                return 1
            t = json.loads((out / "result.json").read_text())["timings"]
            steady = t["steady_solve_seconds"]
            runs.append(
                {
                    "run": run + 1,
                    "first_window_solve_s": round(t["first_solve_seconds"], 2),
                    "steady_window_solve_s": None if steady is None else round(steady, 2),
                    "compile_s": None
                    if steady is None
                    else round(t["first_solve_seconds"] - steady, 2),
                    "track_s": round(t["total_seconds"], 2),
                    "process_wall_s": round(wall, 2),
                    "cache_mib": round(_folder_mib(cache), 1),
                }
            )
    finally:
        shutil.rmtree(work, ignore_errors=True)
    report = {
        "benchmark": "compile_cache",
        "sequence": seq.name,
        "mode": args.mode,
        "cpu_devices": args.cpu_devices,
        "runs": runs,
    }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
