"""``grag-jax demo``: the main job end to end on a built-in synthetic sequence, no downloads.

Generates a rendered hand-object sequence with ground truth and simulated Stage 1–2 errors,
tracks it with Stage 3, evaluates the initialisation ("before") and the result ("after") on
the same metrics, prints the table and writes an overlay image and per-frame error plots.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ._cache import add_compile_cache_option, apply_compile_cache


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="synthesise, track and evaluate a built-in sequence (before vs after)",
        description=(
            "Generate a built-in synthetic sequence (a hand grasping and moving a procedural "
            "object, with ground truth and Stage 1-2 errors), track it with Stage 3, evaluate "
            "the initialisation and the result on the HOLD/ARCTIC metrics, print the table, "
            "and write an overlay image and per-frame error plots. Needs no external data."
        ),
    )
    parser.add_argument("--out", type=Path, default=Path("demo_output"), help="output folder")
    parser.add_argument(
        "--object",
        default="printed_box",
        help="procedural object: printed_box, bottle or mug (default printed_box)",
    )
    parser.add_argument("--frames", type=int, default=22, help="number of frames (default 22)")
    parser.add_argument("--width", type=int, default=320, help="image width (default 320)")
    parser.add_argument("--height", type=int, default=240, help="image height (default 240)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config field (repeatable)",
    )
    add_compile_cache_option(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import json

    import numpy as np

    from ..config import load_config
    from ..evaluation import (
        evaluate_sequence,
        format_table,
        load_result,
        result_from_initialisation,
    )
    from ..formats import open_sequence, read_gaussian_ply, write_json
    from ..synth import SynthConfig, generate_sequence
    from ..tracker import overlay_montage, plot_errors, track_sequence, write_result

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    apply_compile_cache(args)
    config = load_config(overrides=args.overrides)
    seq = out / "sequence"
    print(f"[1/4] synthesising {args.frames} frames ({args.object}) -> {seq}")
    generate_sequence(
        SynthConfig(
            object=args.object,
            num_frames=args.frames,
            width=args.width,
            height=args.height,
            seed=args.seed,
        ),
        seq,
        overwrite=True,
    )
    print("[2/4] tracking (Stage 3)")
    tracked_dir = out / "tracked"
    result = track_sequence(seq, tracked_dir, config, restart=True)
    write_result(tracked_dir, result, config, extra={"sequence": str(seq.resolve())})
    t = result.timings
    print(
        f"      {t['windows']} windows in {t['total_seconds']:.1f} s "
        f"(first window incl. compile {t['first_solve_seconds']:.1f} s)"
    )
    print("[3/4] evaluating before and after")
    init_result = result_from_initialisation(seq)
    reports = {
        "init (before)": evaluate_sequence(init_result, seq),
        "tracked (after)": evaluate_sequence(load_result(tracked_dir), seq),
    }
    write_json(out / "metrics.json", reports)
    print(format_table({k: v["summary"] for k, v in reports.items()}))
    print("[4/4] pictures")
    reader = open_sequence(seq)
    points = np.asarray(read_gaussian_ply(reader.gaussians_path).means, np.float64)[::4]
    init_state = dataclasses.replace(reader.init(), joints3d=init_result.joints3d)
    overlay = overlay_montage(
        reader, {"init": init_state, "tracked": result.state}, points, out / "overlay.png"
    )
    plot = plot_errors({k: v["per_frame"] for k, v in reports.items()}, out / "errors.png")
    print(
        json.dumps(
            {
                "sequence": str(seq),
                "result": str(tracked_dir / "result.npz"),
                "metrics": str(out / "metrics.json"),
                "overlay": str(overlay),
                "errors_plot": str(plot),
            },
            indent=2,
        )
    )
    print(f"\nresults: {out.resolve()}")
    _overlay_video(out, tracked_dir, seq)
    return 0


def _overlay_video(out: Path, tracked_dir: Path, seq: Path) -> None:
    """The overlay video and the viewer command, when the viewer extra is installed."""
    import importlib.util

    if importlib.util.find_spec("av") is None:
        print("overlay video and 3D viewer: pip install 'grag_jax[viewer]'")
        return
    from ..viewer import load_scene, write_overlay_video

    scene = load_scene([tracked_dir], seq, with_gt=False, with_metrics=False)
    video = write_overlay_video(scene, out / "overlay.mp4")
    print(f"overlay video: {video}")
    print(f"3D viewer:     grag-jax view {tracked_dir} --seq {seq}")
