"""``grag-jax hand-preview --out DIR``: render the hand model in open, fist and pinch poses."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "hand-preview",
        help="render the hand model (procedural default, MANO pkl or glTF) to PNG",
        description=(
            "Render a hand model in three poses (open, fist, pinch), each from the palm, the "
            "back and the thumb side, to DIR/hand_<pose>.png and DIR/hand_preview.png. "
            "Without --model the embedded procedural hand is used."
        ),
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument(
        "--model",
        metavar="PATH",
        default=None,
        help="a MANO_RIGHT.pkl / MANO_LEFT.pkl or a skinned glTF hand (.glb/.gltf)",
    )
    parser.add_argument("--side", choices=("right", "left"), default=None,
                        help="hand side (default: right, or as the model file says)")  # fmt: skip
    parser.add_argument("--size", type=int, default=400, help="pixels per view (default 400)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..hand import (
        GLTFFormatError,
        MANOFormatError,
        default_hand,
        load_gltf_hand,
        load_mano_pkl,
        render_preset_poses,
    )

    try:
        if args.model is None:
            model = default_hand(args.side or "right")
        elif Path(args.model).suffix.lower() in (".glb", ".gltf"):
            model = load_gltf_hand(args.model, side=args.side)
        else:
            model = load_mano_pkl(args.model, side=args.side)
    except (OSError, GLTFFormatError, MANOFormatError) as err:
        print(f"error: {err}")
        return 1
    for path in render_preset_poses(model, args.out, size=args.size):
        print(path)
    return 0
