"""``grag-jax validate SEQ_DIR``: check a sequence folder, one line per problem."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "validate",
        help="check a sequence folder against the format (exit 1 on any problem)",
        description=(
            "Check a sequence folder (format version 1, see docs/FORMAT.md) before any "
            "compute: missing files, shapes and dtypes, frame counts, non-finite values, "
            "non-binary masks, invalid intrinsics and rotations. Prints one line per problem "
            "and exits 1 if there is any, 0 if the folder is valid."
        ),
    )
    parser.add_argument("sequences", nargs="+", metavar="SEQ_DIR", help="sequence folder(s)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..formats import validate_sequence

    status = 0
    for root in args.sequences:
        problems = validate_sequence(root)
        if problems:
            status = 1
            print(f"{root}: INVALID, {len(problems)} problem(s)")
            for problem in problems:
                print(f"  {root}/{problem}")
        else:
            print(f"{root}: valid")
    return status
