"""``grag-jax info SEQ_DIR``: a summary of a sequence folder."""

from __future__ import annotations

import argparse
import json


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "info",
        help="summarise a sequence folder (frames, size, fps, windows, contact, ground truth)",
        description=(
            "Print what a sequence folder holds: frame count, image size, fps, duration, hand "
            "side, depth and mask kinds, the Stage 3 windows it splits into, contact frames, "
            "the Gaussian asset size and whether ground truth is present."
        ),
    )
    parser.add_argument("sequence", metavar="SEQ_DIR", help="sequence folder")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    parser.add_argument("--window", type=int, default=8, help="window size (default 8)")
    parser.add_argument("--stride", type=int, default=7, help="window stride (default 7)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..formats import FormatError, open_sequence, read_gaussian_ply, window_starts
    from ._errors import CliError

    if args.window < 2 or not 1 <= args.stride < args.window:
        raise CliError(
            f"--window must be >= 2 and 1 <= --stride < --window, got {args.window}/{args.stride}"
        )
    hint = f" (run `grag-jax validate {args.sequence}` for every problem)"
    try:
        reader = open_sequence(args.sequence)
    except (FormatError, OSError) as err:
        raise CliError(f"{err}{hint}") from None
    except KeyError as err:
        raise CliError(f"{args.sequence}: missing array {err}{hint}") from None
    meta = reader.meta
    info = {
        "path": str(reader.root),
        "num_frames": meta.num_frames,
        "fps": meta.fps,
        "duration_s": round(meta.num_frames / meta.fps, 3),
        "image_size": [meta.width, meta.height],
        "hand_side": meta.hand_side,
        "hand_model": meta.hand_model,
        "depth_kind": meta.depth_kind,
        "mask_kind": meta.mask_kind,
        "windows": len(window_starts(meta.num_frames, args.window, args.stride)),
        "contact_frames": int(reader.contact.sum()),
        "detected_joints_fraction": round(float((reader.joints2d_conf > 0).mean()), 3),
        "object_gaussians": None,
        "object_mesh": meta.object_mesh,
        "ground_truth": reader.has_ground_truth(),
        "source": meta.source.get("importer") if isinstance(meta.source, dict) else None,
    }
    if reader.gaussians_path.is_file():
        try:
            info["object_gaussians"] = int(read_gaussian_ply(reader.gaussians_path).num_gaussians)
        except ValueError as err:
            raise CliError(f"{err}{hint}") from None
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        width = max(len(k) for k in info)
        for key, value in info.items():
            print(f"{key:<{width}}  {value}")
    return 0
