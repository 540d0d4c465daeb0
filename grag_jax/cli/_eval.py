"""``grag-jax eval``: score tracking results (or the initialisation) against ground truth."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval",
        help="HOLD/ARCTIC metrics of a result against a sequence's ground truth",
        description=(
            "Score RESULT (a folder with result.npz, or a result.npz, or the word 'init' for "
            "the sequence's own Stage 1-2 initialisation) against the ground truth of --gt. "
            "With several sequences give one RESULT per --gt (or a single 'init'); the mean "
            "over the successful sequences is added. Writes JSON and prints a table. "
            "See docs/EVALUATION.md."
        ),
    )
    parser.add_argument(
        "results", nargs="+", metavar="RESULT", help="result folder / result.npz, or 'init'"
    )
    parser.add_argument(
        "--gt", nargs="+", required=True, metavar="SEQ", help="sequence folder(s) with ground truth"
    )
    parser.add_argument(
        "--out",
        default=None,
        help="JSON report path (default: metrics.json beside the first RESULT, "
        "or in the first sequence for 'init')",
    )
    parser.add_argument(
        "--icp-starts",
        type=int,
        default=8,
        help="random ICP restarts besides the 24 cube rotations (default 8)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..evaluation import (
        evaluate_sequence,
        load_result,
        result_from_initialisation,
        write_report,
    )

    results = list(args.results)
    if len(results) == 1 and len(args.gt) > 1:
        if results[0] != "init":
            print("eval: give one RESULT per --gt sequence (or the single word 'init')")
            return 2
        results = results * len(args.gt)
    if len(results) != len(args.gt):
        print(f"eval: {len(results)} result(s) for {len(args.gt)} sequence(s)")
        return 2
    reports, names = [], []
    for res, seq in zip(results, args.gt, strict=True):
        result = result_from_initialisation(seq) if res == "init" else load_result(res)
        reports.append(evaluate_sequence(result, seq, icp_random_starts=args.icp_starts))
        names.append(Path(seq).name + (" (init)" if res == "init" else ""))
    if args.out is not None:
        out = Path(args.out)
    elif results[0] == "init":
        out = Path(args.gt[0]) / "metrics_init.json"
    else:
        base = Path(results[0])
        out = (base if base.is_dir() else base.parent) / "metrics.json"
    print(write_report(out, reports, names))
    print(f"report: {out}")
    return 0
