"""``grag-jax import {video,hold} OUT ...``: build a sequence folder from upstream outputs."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "import",
        help="assemble a sequence folder from a video and upstream outputs, or a HOLD folder",
        description=(
            "Convert the outputs of the preprocessing models into a sequence folder (format "
            "version 1). 'video': frames (video or image folder, resampled to --fps), masks, "
            "Depth Anything 3 results.npz, Dyn-HaMR *_world_results.npz, SAM 3D Objects PLY "
            "and layout poses, and a VLM contact answer. 'hold': a HOLD build/ folder. "
            "Every conversion is described in docs/IMPORT.md and recorded in meta.json."
        ),
    )
    sources = parser.add_subparsers(dest="source", metavar="SOURCE", required=True)

    video = sources.add_parser(
        "video",
        help="a video (or image folder) and upstream outputs",
        description=(
            "Assemble a sequence from frames (a video or an image folder, resampled to --fps), "
            "masks, Depth Anything 3 results, a Dyn-HaMR world trajectory, a SAM 3D Objects "
            "asset and poses, and VLM contact intervals; then validate it (docs/IMPORT.md)."
        ),
    )
    video.add_argument("out", metavar="OUT", help="sequence folder to create")
    video.add_argument("--frames", required=True, help="video file or image folder")
    video.add_argument("--fps", type=float, default=10.0, help="output frame rate (default 10)")
    video.add_argument(
        "--source-fps",
        type=float,
        default=None,
        help="frame rate of an image folder (default: --fps), or a video override",
    )
    video.add_argument("--object-masks", help="folder of binary object masks (one PNG a frame)")
    video.add_argument("--hand-masks", help="folder of binary hand masks (one PNG a frame)")
    video.add_argument(
        "--left-hand-masks", help="with --hands both: folder of binary left-hand masks"
    )
    video.add_argument(
        "--right-hand-masks", help="with --hands both: folder of binary right-hand masks"
    )
    video.add_argument("--label-masks", help="folder of HOLD label images instead of the two")
    video.add_argument("--da3", help="Depth Anything 3 results.npz")
    video.add_argument(
        "--da3-scale",
        type=float,
        default=1.0,
        help="multiply DA3 depth and camera translations (default 1, metric)",
    )
    video.add_argument(
        "--da3-min-conf", type=float, default=None, help="drop DA3 depth with confidence below this"
    )
    video.add_argument("--dynhamr", required=True, help="Dyn-HaMR *_world_results.npz")
    video.add_argument(
        "--track",
        type=int,
        default=None,
        help="Dyn-HaMR track index (default: the track of --hand)",
    )
    for side in ("left", "right"):
        video.add_argument(
            f"--{side}-track",
            type=int,
            default=None,
            help=f"with --hands both: Dyn-HaMR track of the {side} hand (default: by is_right)",
        )
    video.add_argument("--sam3d-ply", required=True, help="SAM 3D Objects Gaussian PLY")
    video.add_argument(
        "--sam3d-poses",
        required=True,
        help="SAM 3D layout poses (.npz/.json: rotation, translation, scale)",
    )
    video.add_argument(
        "--sam3d-frame",
        type=int,
        default=0,
        help="the frame a single SAM 3D pose belongs to (default 0)",
    )
    video.add_argument(
        "--no-fix-flips", action="store_true", help="keep the object trajectory's half-turn flips"
    )
    video.add_argument(
        "--cameras",
        choices=("da3", "dynhamr"),
        default=None,
        help="camera source (default: da3 when --da3 is given)",
    )
    video.add_argument(
        "--depth-kind",
        choices=("pointmap", "depth"),
        default="pointmap",
        help="store back-projected pointmaps (default) or z-depth",
    )
    _common(video)
    video.set_defaults(func=run)

    hold = sources.add_parser(
        "hold",
        help="a HOLD build/ folder",
        description=(
            "Assemble a sequence from a HOLD build/ folder (images, label masks, data.npy "
            "cameras and MANO and object poses); then validate it (docs/IMPORT.md)."
        ),
    )
    hold.add_argument("out", metavar="OUT", help="sequence folder to create")
    hold.add_argument("build", metavar="BUILD_DIR", help="HOLD build folder (data.npy inside)")
    hold.add_argument(
        "--fps", type=float, default=10.0, help="frame rate of HOLD's frames (default 10)"
    )
    hold.add_argument(
        "--gaussians",
        default=None,
        help="3DGS PLY in HOLD's object frame (default: built from pts.cano)",
    )
    _common(hold)
    hold.set_defaults(func=run)


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--hand",
        choices=("right", "left"),
        default="right",
        help="the tracked hand; with --hands both, the hand single-hand consumers use "
        "(default right)",
    )
    parser.add_argument(
        "--hands",
        choices=("one", "both"),
        default="one",
        help="import the --hand hand (default) or both hands into a two-hand folder",
    )
    parser.add_argument(
        "--hand-model",
        default=None,
        help="MANO .pkl (or rigged glTF hand) the upstream hand parameters refer to, recorded "
        "in meta.json (default: the built-in procedural hand)",
    )
    parser.add_argument(
        "--contact",
        default=None,
        help="VLM answer JSON (contact_intervals, no_contact_before_sec; with --hands both "
        "one per hand, {'left': ..., 'right': ...}); default: mask-proximity fallback",
    )
    parser.add_argument(
        "--contact-dilation",
        type=int,
        default=3,
        help="max-pool kernel of the mask-proximity fallback (default 3)",
    )
    parser.add_argument(
        "--joints2d",
        choices=("project", "none"),
        default="project",
        help="2D joints: project the imported hand (default) or leave empty",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")


def _per_hand(args: argparse.Namespace, name: str, single):
    """``--<name>``'s value, or ``{side: value}`` from ``--left-<name>`` / ``--right-<name>``
    when either is given (a two-hand import); the library reports a missing or extra side."""
    sides = {
        side: getattr(args, f"{side}_{name}")
        for side in ("left", "right")
        if getattr(args, f"{side}_{name}") is not None
    }
    if sides and single is not None:
        flag = name.replace("_", "-")
        raise ValueError(f"give --{flag} (one hand) or --left-{flag}/--right-{flag}, not both")
    return sides or single


def run(args: argparse.Namespace) -> int:
    from ..adapters import AdapterError, import_hold, import_sequence
    from ..formats import FormatError, validate_sequence

    if Path(args.out).exists() and not args.overwrite:
        # The library says "overwrite=True"; on the command line it is a flag.
        print(f"grag-jax import: --out {args.out}: already exists; pass --overwrite to replace it")
        return 2
    try:
        common = dict(
            hand_side=args.hand,
            hands=args.hands,
            contact=args.contact,
            contact_kernel=args.contact_dilation,
            joints2d=args.joints2d,
            hand_model=args.hand_model,
            overwrite=args.overwrite,
        )
        if args.source == "hold":
            out = import_hold(
                args.out, args.build, fps=args.fps, gaussians=args.gaussians, **common
            )
        else:
            out = import_sequence(
                args.out,
                frames=args.frames,
                fps=args.fps,
                source_fps=args.source_fps,
                object_masks=args.object_masks,
                hand_masks=_per_hand(args, "hand_masks", args.hand_masks),
                label_masks=args.label_masks,
                da3=args.da3,
                da3_scale=args.da3_scale,
                da3_min_conf=args.da3_min_conf,
                dynhamr=args.dynhamr,
                dynhamr_track=_per_hand(args, "track", args.track),
                sam3d_ply=args.sam3d_ply,
                sam3d_poses=args.sam3d_poses,
                sam3d_frame=args.sam3d_frame,
                fix_flips=not args.no_fix_flips,
                cameras=args.cameras,
                depth_kind=args.depth_kind,
                **common,
            )
    except (AdapterError, FormatError, FileExistsError, ValueError) as err:
        print(f"grag-jax import: {err}")
        return 2  # an input error (docs: README "When something goes wrong")
    problems = validate_sequence(out)
    if problems:
        print(f"{out}: written but INVALID, {len(problems)} problem(s)")
        for problem in problems:
            print(f"  {out}/{problem}")
        return 1
    print(f"{out}: imported and valid")
    return 0
