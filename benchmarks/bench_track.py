"""Stage 3 at the paper's settings on a 100-frame sequence: compile time, steady state, memory.

    python benchmarks/bench_track.py [--frames 100] [--width 640] [--height 480]
        [--mode sequential|parallel] [--solver adamw|bfgs|nonlinear_cg] [--dir DIR]
        [--set key=value ...] [--preset default|fast] [--evaluate] [--cpu-devices N]

Generates (once, into DIR) a synthetic sequence with ground truth, tracks it in a fresh
process and prints JSON: compile time (first window minus a steady window), steady-state
seconds per 100 frames (all windows after the first, plus host preprocessing, scaled to 100
frames), peak resident memory, the device, and with --evaluate the before/after metrics.
Run it on a GPU machine unchanged: JAX picks the accelerator.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def bench_sequence(
    folder: Path, obj: str, frames: int, width: int, height: int, hands: str = "right"
) -> Path:
    """The benchmark's synthetic sequence (seed 7) in ``folder``, generated when missing
    (``hands="both"``: the two-hand handover)."""
    from grag_jax.synth import SynthConfig, generate_sequence

    both = hands == "both"
    seq = folder / f"{obj}_{frames}_{width}x{height}{'_two_hands' if both else ''}"
    if not (seq / "meta.json").is_file():
        config = SynthConfig(
            object=obj,
            num_frames=frames,
            width=width,
            height=height,
            seed=7,
            hands="both" if both else None,
        )
        generate_sequence(config, seq)
    return seq


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--object", default="printed_box")
    parser.add_argument(
        "--hands",
        default="right",
        choices=("right", "both"),
        help="both: a two-hand handover (window.hands decides whether both are modelled)",
    )
    parser.add_argument("--mode", default="sequential", choices=("sequential", "parallel"))
    parser.add_argument("--solver", default="adamw", choices=("adamw", "bfgs", "nonlinear_cg"))
    parser.add_argument("--parallel-chunk", type=int, default=8)
    parser.add_argument("--dir", type=Path, default=ROOT / "bench_output" / "track")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--preset", default="default", help="configs/<preset>.toml")
    parser.add_argument("--evaluate", action="store_true", help="also score before/after")
    parser.add_argument(
        "--cpu-devices", type=int, default=1, help="host devices (parallel mode: one per core)"
    )
    args = parser.parse_args(argv)

    import jax

    if args.cpu_devices != 1:
        from grag_jax.runtime import use_cpu_devices

        use_cpu_devices(args.cpu_devices)

    from grag_jax.config import load_config, preset_path
    from grag_jax.tracker import track_sequence

    seq = bench_sequence(args.dir, args.object, args.frames, args.width, args.height, args.hands)
    config = load_config(
        preset_path(args.preset), [f"optimizer.solver={args.solver}", *args.overrides]
    )
    start = time.perf_counter()
    result = track_sequence(seq, None, config, mode=args.mode, parallel_chunk=args.parallel_chunk)
    wall = time.perf_counter() - start
    t = result.timings
    solves = t["solves"]
    steady = t["steady_solve_seconds"]
    prepare_per_window = t["prepare_seconds"] / max(t["windows"], 1)
    if steady is None:
        steady = t["first_solve_seconds"]
    compile_s = t["first_solve_seconds"] - steady
    windows_per_solve = t["windows"] / solves
    steady_total = solves * steady + t["prepare_seconds"]
    report = {
        "benchmark": "stage3_track",
        "device": str(jax.devices()[0]),
        "devices": len(jax.devices()),
        "platform": jax.devices()[0].platform,
        "frames": args.frames,
        "hands": args.hands,
        "hands_modelled": 1 if result.hand_results is None else len(result.hand_results),
        "image_size": [args.width, args.height],
        "mode": args.mode,
        "preset": args.preset,
        "solver": args.solver,
        "steps_per_window": config.window.steps,
        "windows": t["windows"],
        "windows_per_solve": windows_per_solve,
        "compile_seconds": round(compile_s, 2),
        "steady_seconds_per_window_solve": round(steady, 3),
        "prepare_seconds_per_window": round(prepare_per_window, 3),
        "steady_seconds_per_100_frames": round(steady_total * 100 / args.frames, 2),
        "wall_seconds_including_compile": round(wall, 2),
        "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
    }
    if args.evaluate:
        from grag_jax.evaluation import evaluate_sequence, result_from_initialisation

        tracked = result.state
        keys = ("mpjpe_mm", "cd_h_sq_cm2", "rot_err_deg", "trans_err_mm", "scale_err_pct")
        for name, res in (("before", result_from_initialisation(seq)), ("after", tracked)):
            summary = evaluate_sequence(res, seq)["summary"]
            report[name] = {k: round(float(summary[k]), 3) for k in keys}
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
