"""``grag-jax synth``: render a synthetic hand-object sequence with ground truth."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "synth",
        help="generate a synthetic sequence (rendered video, inputs with errors, ground truth)",
        description=(
            "Render a hand grasping and moving an object (reach, grasp, manipulate, release) "
            "and write it in the sequence format: RGB, masks, depth, 2D joints and contact with "
            "simulated Stage 1-2 errors, the Gaussian asset, and the exact ground truth in gt/. "
            "See docs/SYNTH.md."
        ),
    )
    parser.add_argument(
        "--object",
        default="printed_box",
        help="procedural name (printed_box, bottle, mug), YCB id "
        "(e.g. 006_mustard_bottle, from ../shared/assets/ycb) or a textured "
        "mesh file (default: printed_box)",
    )
    parser.add_argument("--frames", type=int, default=40, help="number of frames (default 40)")
    parser.add_argument("--out", required=True, help="output sequence folder")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--width", type=int, default=640, help="image width (default 640)")
    parser.add_argument("--height", type=int, default=480, help="image height (default 480)")
    parser.add_argument("--fps", type=float, default=10.0, help="frame rate (default 10)")
    parser.add_argument(
        "--camera",
        choices=("static", "orbit", "handheld"),
        default="static",
        help="camera motion (default static)",
    )
    parser.add_argument(
        "--occlusion",
        choices=("light", "heavy"),
        default="light",
        help="light: grasp from the side; heavy: hand between camera and object",
    )
    parser.add_argument(
        "--noise",
        choices=("none", "light", "medium", "heavy"),
        default="medium",
        help="Stage 1-2 error level (default medium)",
    )
    parser.add_argument(
        "--mask-noise",
        type=float,
        default=0.0,
        metavar="PX",
        help="segmenter errors on top of --noise: every mask's outline wobbles by a smooth "
        "field of this std and grows or shrinks by as much per sequence (pixels; default 0: "
        "exact masks)",
    )
    parser.add_argument(
        "--occluded-joints",
        type=float,
        default=0.0,
        metavar="PX",
        help="a detector's errors on top of --noise: the 2D joints the image does not show "
        "(behind the object, the other hand or the palm) are detected this far off (std, "
        "pixels) at half confidence (default 0: like the visible ones)",
    )
    parser.add_argument(
        "--hands",
        "--hand",
        dest="hands",
        choices=("right", "left", "both"),
        default="right",
        help="which hand grasps the object, or both (a two-hand sequence; hand_side right) "
        "(default right)",
    )
    parser.add_argument(
        "--scenario",
        choices=("handover", "carry", "twist"),  # grag_jax.synth.SCENARIOS (a test checks)
        help="with --hands both: handover (default; right to left), carry (both hold "
        "throughout) or twist (the left holds, the right turns the object)",
    )
    parser.add_argument(
        "--hand-model",
        default="procedural",
        metavar="MODEL",
        help="the hand model: procedural (default), a MANO .pkl or a rigged glTF .glb/.gltf",
    )
    parser.add_argument("--montage", metavar="PNG", help="also write a montage image here")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing folder")
    parser.add_argument("--quiet", action="store_true", help="no per-frame progress")
    parser.set_defaults(func=run)


#: Fewest frames the reach-grasp-manipulate-release scenario can be rendered in.
MIN_FRAMES = 4
#: Smallest image side the rasteriser and the masks make sense at.
MIN_SIDE = 16


def _check_args(args: argparse.Namespace) -> None:
    from pathlib import Path

    from ._errors import CliError

    if args.frames < MIN_FRAMES:
        raise CliError(f"--frames must be at least {MIN_FRAMES}, got {args.frames}")
    for name in ("width", "height"):
        if getattr(args, name) < MIN_SIDE:
            raise CliError(
                f"--{name} must be at least {MIN_SIDE} pixels, got {getattr(args, name)}"
            )
    if not args.fps > 0:
        raise CliError(f"--fps must be positive, got {args.fps}")
    for flag in ("mask_noise", "occluded_joints"):
        if not getattr(args, flag) >= 0:
            name = "--" + flag.replace("_", "-")
            raise CliError(f"{name} must be at least 0 pixels, got {getattr(args, flag)}")
    if args.scenario is not None and args.hands != "both":
        raise CliError(f"--scenario {args.scenario} needs --hands both, got --hands {args.hands}")
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise CliError(f"--out {out}: already exists; pass --overwrite to replace it")
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out}: exists and is not a folder")


def run(args: argparse.Namespace) -> int:
    import time

    from ..formats import validate_sequence
    from ..synth import (
        SynthConfig,
        generate_sequence,
        sequence_montage,
        with_mask_noise,
        with_occluded_joints,
    )
    from ._errors import CliError

    _check_args(args)

    from pathlib import Path

    from ..synth import PROCEDURAL_OBJECTS, ycb_object_ids, ycb_root

    spec = args.object
    if not (
        spec in PROCEDURAL_OBJECTS
        or (ycb_root() / spec / "textured.obj").is_file()
        or Path(spec).is_file()
    ):
        known = ", ".join(list(PROCEDURAL_OBJECTS) + ycb_object_ids())
        raise CliError(f"--object {spec!r}: not a procedural object, YCB id or mesh file ({known})")
    from ..hand import load_hand_model

    sides = ("left", "right") if args.hands == "both" else (args.hands,)
    try:
        for side in sides:
            load_hand_model(args.hand_model, side)
    except (ValueError, OSError) as err:
        raise CliError(f"--hand-model {args.hand_model!r}: {err}") from None
    cfg = SynthConfig(
        object=args.object,
        num_frames=args.frames,
        width=args.width,
        height=args.height,
        fps=args.fps,
        seed=args.seed,
        camera=args.camera,
        occlusion=args.occlusion,
        noise=with_occluded_joints(
            with_mask_noise(args.noise, args.mask_noise), args.occluded_joints
        ),
        hand_side="right" if args.hands == "both" else args.hands,
        hand_model=args.hand_model,
        hands="both" if args.hands == "both" else None,
        scenario=args.scenario,
    )
    t0 = time.perf_counter()
    out = generate_sequence(cfg, args.out, overwrite=args.overwrite, progress=not args.quiet)
    problems = validate_sequence(out)
    print(
        f"{out}: {cfg.num_frames} frames in {time.perf_counter() - t0:.1f} s, "
        f"{'valid' if not problems else f'{len(problems)} format problem(s)'}"
    )
    for p in problems:
        print(f"  {p}")
    if args.montage:
        print(f"montage: {sequence_montage(out, args.montage)}")
    return 1 if problems else 0
