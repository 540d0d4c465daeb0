"""``grag-jax video``: an overlay video of results drawn over the input frames."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._cache import add_compile_cache_option, apply_compile_cache


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "video",
        help="overlay video (MP4): tracked hand mesh and object splats over the input frames",
        description=(
            "Render, at the sequence's fps, every input frame with the tracked hand mesh and "
            "the object's Gaussian splats drawn over it by grag_jax's own rasteriser, side by "
            "side with the initialisation (one panel per RESULT), and write an H.264 MP4 that "
            "plays in a browser. Needs the viewer extra: pip install 'grag_jax[viewer]'."
        ),
    )
    parser.add_argument(
        "results", nargs="+", type=Path, metavar="RESULT", help="result folder(s) or result.npz"
    )
    parser.add_argument(
        "--seq",
        type=Path,
        default=None,
        help="the sequence folder (default: the one named in RESULT/result.json)",
    )
    parser.add_argument(
        "--out", type=Path, default=Path("overlay.mp4"), help="output MP4 (default overlay.mp4)"
    )
    parser.add_argument("--no-init", action="store_true", help="no initialisation panel")
    parser.add_argument("--fps", type=float, default=None, help="frame rate (default: sequence's)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_compile_cache_option(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import importlib.util
    import time

    if importlib.util.find_spec("av") is None:
        print(
            "video: the Python package 'av' (PyAV) is not installed; install the viewer extra: "
            "pip install 'grag_jax[viewer]'"
        )
        return 1
    if args.fps is not None and not args.fps > 0:
        print(f"video: --fps must be positive, got {args.fps}")
        return 2
    from ..viewer import ViewerInputError, load_scene, write_overlay_video

    t0 = time.perf_counter()
    apply_compile_cache(args)
    try:
        scene = load_scene(
            args.results, args.seq, with_init=not args.no_init, with_gt=False, with_metrics=False
        )
    except ViewerInputError as err:
        print(f"video: {err}")
        return 1
    out = write_overlay_video(scene, args.out, fps=args.fps, progress=not args.quiet)
    names = [la.name for la in scene.layers]
    print(
        f"wrote {out}: {scene.num_frames} frames, panels {', '.join(names)} "
        f"in {time.perf_counter() - t0:.1f} s"
    )
    return 0
