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
            "non-binary masks, invalid intrinsics and rotations, Gaussian assets the tracker "
            "cannot use. Prints one line per problem and exits 1 if there is any, 0 if the "
            "folder is valid; inputs with no usable signal (no object or hand pixels, contact "
            "outside the video, no detected joint) are reported as warnings."
        ),
    )
    parser.add_argument("sequences", nargs="+", metavar="SEQ_DIR", help="sequence folder(s)")
    parser.set_defaults(func=run)


def problem_line(root: str, problem) -> str:
    """``  ROOT/FILE: FIELD: MESSAGE`` (the root alone for problems of the folder itself)."""
    return f"  {root}/{problem}" if problem.file else f"  {root}: {problem}"


def run(args: argparse.Namespace) -> int:
    from ..formats import check_sequence

    status = 0
    for root in args.sequences:
        report = check_sequence(root)
        if report.problems:
            status = 1
            print(f"{root}: INVALID, {len(report.problems)} problem(s)")
            for problem in report.problems:
                print(problem_line(root, problem))
        else:
            print(
                f"{root}: valid"
                + (f", {len(report.warnings)} warning(s)" if report.warnings else "")
            )
        for warning in report.warnings:
            print(f"warning: {problem_line(root, warning).strip()}")
    return status
