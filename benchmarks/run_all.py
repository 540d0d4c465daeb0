"""``make bench``: the quick benchmark set, each in a fresh process, into one JSON summary.

    python benchmarks/run_all.py [--out bench_output/summary.json] [--only NAME ...]
        [--timeout 600] [--list]

Every entry runs one ``benchmarks/bench_*.py`` at small sizes (a few minutes in all on a
laptop CPU; JAX picks the device, so the same command measures a GPU), parses the JSON that
benchmark prints and stores it under its name with the command, the wall time and the status.
Units: each benchmark's own JSON names its units in its keys (``_ms``, ``_s``, ``_mib``,
``_per_100_frames``) or in a ``units`` field; the summary adds ``wall_s`` (seconds) per
entry. A failed or timed-out entry is recorded with its error and the rest still run; the
exit status is 1 when any failed.

Not in the quick set, because they need prepared inputs or run for long: ``bench_track.py``
at the paper's sizes, ``bench_online.py`` (needs suite sequences), ``suite.py``,
``ablation.py``, ``gradient_share.py`` and ``fault_corpus.py``; run those directly.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HERE = Path(__file__).resolve().parent

#: name -> (script, quick arguments, what it measures).
QUICK = {
    "hand": ("bench_hand.py", ["--repeats", "5"], "hand forward, SDF and gradient, one window"),
    "sog": ("bench_sog.py", ["--repeats", "5"], "image SoG, object SoG and kNN"),
    "objective": (
        "bench_objective.py",
        ["--repeats", "3", "--no-anisotropic"],
        "value and gradient of the full objective, one window",
    ),
    "bound": (
        "bench_bound.py",
        ["--repeats", "3"],
        "this machine's rates and the arithmetic lower bound of one objective step",
    ),
    "render": (
        "bench_render.py",
        ["--object", "printed_box", "--repeats", "2", "--width", "320", "--height", "240"],
        "synthetic renderer per frame",
    ),
    "memory": (
        "bench_memory.py",
        ["--frames", "200", "--width", "320", "--height", "240"],
        "peak memory of iterating every window of a sequence",
    ),
    "contact": (
        "bench_contact.py",
        ["--quick", "--frames", "12"],
        "mask-proximity contact against the ground truth",
    ),
    "track": (
        "bench_track.py",
        ["--frames", "15", "--width", "160", "--height", "120"],
        "Stage 3 tracking of a short small sequence (compile and steady state)",
    ),
    "viewer": (
        "bench_viewer.py",
        ["--frames", "20", "--width", "160", "--height", "120"],
        "viewer start, overlay video and Rerun recording",
    ),
}


def parse_report(stdout: str) -> dict:
    """The JSON object a benchmark printed: the whole output, or from the first line that
    starts one (some print progress lines first)."""
    text = stdout.strip()
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        pass
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("{"):
            try:
                return json.loads("\n".join(lines[i:]))
            except json.JSONDecodeError:
                continue
    raise ValueError("no JSON object in the benchmark's output")


def run_one(name: str, timeout: float, workdir: Path) -> dict:
    """Run the quick entry ``name``; its record for the summary."""
    script, extra, what = QUICK[name]
    cmd = [sys.executable, str(HERE / script), *extra]
    if name == "track":
        cmd += ["--dir", str(workdir / "track")]
    if name == "contact":
        cmd += ["--workdir", str(workdir / "contact")]
    entry: dict = {"what": what, "command": ["python", f"benchmarks/{script}", *cmd[2:]]}
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(
            cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout, check=False
        )
    except subprocess.TimeoutExpired:
        entry.update(status="timeout", wall_s=round(time.perf_counter() - t0, 2))
        entry["error"] = f"did not finish in {timeout:g} s"
        return entry
    entry["wall_s"] = round(time.perf_counter() - t0, 2)
    if proc.returncode != 0:
        tail = "\n".join(proc.stderr.strip().splitlines()[-5:])
        entry.update(status="failed", error=f"exit status {proc.returncode}: {tail}")
        return entry
    try:
        entry["result"] = parse_report(proc.stdout)
    except ValueError as err:
        entry.update(status="failed", error=str(err))
        return entry
    entry["status"] = "ok"
    return entry


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "bench_output" / "summary.json")
    parser.add_argument("--only", nargs="*", default=None, choices=sorted(QUICK))
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds per benchmark")
    parser.add_argument("--list", action="store_true", help="list the entries and exit")
    args = parser.parse_args(argv)
    if args.list:
        for name, (script, extra, what) in QUICK.items():
            print(f"{name:10s} {script} {' '.join(extra)}  ({what})")
        return 0
    names = args.only or list(QUICK)
    workdir = args.out.parent / "run_all"
    workdir.mkdir(parents=True, exist_ok=True)
    summary: dict = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "units": {"wall_s": "s (whole process, start-up and compilation included)"},
        "benchmarks": {},
    }
    t0 = time.perf_counter()
    for name in names:
        print(f"[{name}] {QUICK[name][2]} ...", flush=True)
        entry = run_one(name, args.timeout, workdir)
        summary["benchmarks"][name] = entry
        print(f"[{name}] {entry['status']} in {entry['wall_s']:.1f} s", flush=True)
        if entry["status"] != "ok":
            print(f"  {entry['error']}", flush=True)
    summary["total_wall_s"] = round(time.perf_counter() - t0, 2)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(args.out.name + ".tmp")
    tmp.write_text(json.dumps(summary, indent=2) + "\n")
    tmp.replace(args.out)
    failed = [n for n, e in summary["benchmarks"].items() if e["status"] != "ok"]
    print(f"{args.out}: {len(names) - len(failed)}/{len(names)} benchmarks ok", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
