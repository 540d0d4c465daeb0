"""``grag-jax demo``: the main job end to end on an embedded default, no downloads."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="run the whole pipeline on a built-in synthetic sequence",
        description=(
            "Generate a built-in example sequence, validate it and summarise it. Needs no "
            "external data. Prints where its results are."
        ),
    )
    parser.add_argument("--out", type=Path, default=Path("demo_output"), help="output folder")
    parser.add_argument("--frames", type=int, default=30, help="number of frames (default 30)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..formats import validate_sequence, write_example_sequence
    from . import _info

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    seq = write_example_sequence(out / "sequence", args.frames, 160, 120, overwrite=True)
    problems = validate_sequence(seq)
    for problem in problems:
        print(f"  {problem}")
    if problems:
        return 1
    _info.run(argparse.Namespace(sequence=str(seq), json=False, window=8, stride=7))
    print(f"\nresults: {out.resolve()}")
    return 0
