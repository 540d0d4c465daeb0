"""``grag-jax eval``: score tracking results (or the initialisation) against ground truth."""

from __future__ import annotations

import argparse

from ._cache import add_compile_cache_option, apply_compile_cache


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval",
        help="HOLD/ARCTIC metrics of a result against a sequence's ground truth",
        description=(
            "Score RESULT (a folder with result.npz, or a result.npz, or the word 'init' for "
            "the sequence's own Stage 1-2 initialisation) against the ground truth of --gt. "
            "With several sequences give one RESULT per --gt (or a single 'init'); the mean "
            "over the successful sequences is added. Prints a table and writes JSON (--out; by "
            "default metrics.json beside the first RESULT, nothing for 'init'). A two-hand "
            "sequence with a two-hand result (or 'init') is scored per hand, combined, and "
            "with the hand-hand MRRPE. A sequence that cannot be scored is reported and "
            "skipped (exit 1). See docs/EVALUATION.md."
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
        help="JSON report path (default: metrics.json beside the first RESULT; "
        "for 'init' no file unless --out is given)",
    )
    parser.add_argument(
        "--icp-starts",
        type=int,
        default=8,
        help="random ICP restarts besides the 24 cube rotations (default 8)",
    )
    add_compile_cache_option(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ._errors import EXIT_FAILED, CliError, explain

    if args.icp_starts < 0:
        raise CliError(f"--icp-starts must be >= 0, got {args.icp_starts}")
    results = list(args.results)
    if len(results) == 1 and len(args.gt) > 1:
        if results[0] != "init":
            raise CliError("eval: give one RESULT per --gt sequence (or the single word 'init')")
        results = results * len(args.gt)
    if len(results) != len(args.gt):
        raise CliError(f"eval: {len(results)} result(s) for {len(args.gt)} sequence(s)")
    if args.out is not None and Path(args.out).is_dir():
        raise CliError(f"--out {args.out}: is a folder; give the JSON file's path")
    apply_compile_cache(args)

    from ..evaluation import write_report

    reports, names, errors, scored = [], [], {}, []
    used: set[str] = set()
    for i, (res, seq) in enumerate(zip(results, args.gt, strict=True)):
        name = Path(seq).name + (" (init)" if res == "init" else "")
        if name in used:  # the same sequence twice (e.g. two results): keep both rows
            name = f"{name} #{i + 1}"
        used.add(name)
        try:
            reports.append(_score(res, seq, name, icp_random_starts=args.icp_starts))
            names.append(name)
            scored.append(res)
        except (ValueError, KeyError, OSError) as err:
            known = explain(err)
            message = known[1] if known is not None else str(err)
            if isinstance(err, KeyError):
                message = f"{seq}: missing field {err}"
            errors[name] = message
            print(f"error: {name}: {message}")
    if not reports:
        print(f"eval: no sequence could be scored ({len(errors)} error(s))")
        return EXIT_FAILED
    if args.out is not None:
        out = Path(args.out)
    elif scored[0] == "init":
        out = None  # the sequence folder is an input: write there only when asked
    else:
        base = Path(scored[0])
        out = (base if base.is_dir() else base.parent) / "metrics.json"
    print(write_report(out, reports, names, errors=errors))
    if out is not None:
        print(f"report: {out}")
    if errors:
        print(f"eval: {len(errors)} of {len(results)} sequence(s) could not be scored (above)")
        return EXIT_FAILED
    return 0


def _score(res: str, seq: str, name: str, **options) -> dict:
    """The report of result ``res`` (or ``"init"``) on sequence ``seq``: per hand and combined
    when both are of two hands, else of the one hand they share (saying so when one of them
    holds two hands)."""
    from ..evaluation import (
        evaluate_hands,
        evaluate_sequence,
        load_hand_results,
        results_from_initialisation,
    )
    from ..formats import open_sequence

    reader = open_sequence(seq)
    side = reader.meta.hand_side
    if res == "init":
        results = results_from_initialisation(reader)
    else:
        results = load_hand_results(res, side=side)
    if len(results) == 2 and len(reader.hands) == 2:
        return evaluate_hands(results, reader, **options)
    if len(results) != len(reader.hands):
        kinds = {1: "single-hand", 2: "two-hand"}
        print(
            f"note: {name}: a {kinds[len(results)]} result for a {kinds[len(reader.hands)]} "
            f"sequence: scored for its hand_side hand {side!r}"
        )
    return evaluate_sequence(results[side], reader, **options)
