"""``grag-jax track SEQ_DIR... --out OUT``: Stage 3 over whole sequences, resumable."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._cache import add_compile_cache_option, apply_compile_cache


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "track",
        help="refine hand and object over whole sequences (Stage 3), resumable",
        description=(
            "Validate each sequence, then run the Stage 3 sliding-window optimisation over it "
            "and write per-frame object poses and scale, hand parameters, 21 joints, the loss "
            "history, timings and the exact config to OUT (docs/OUTPUT.md). Finished windows "
            "are checkpointed: running the same command again after an interruption resumes "
            "where it stopped. Several SEQ_DIRs are tracked together as one batch (vmapped, "
            "and sharded over all JAX devices); their results go to OUT/<sequence name>/."
        ),
    )
    parser.add_argument("sequences", nargs="+", metavar="SEQ_DIR", help="sequence folder(s)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        help="TOML config (default: configs/default.toml, the paper's values)",
    )
    parser.add_argument(
        "--preset",
        default=None,
        metavar="NAME",
        help="a config shipped in configs/: default (the paper's values), fast (half the "
        "steps) or fastest (a quarter), at larger rates (README, Presets); not with --config",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config field, e.g. --set window.steps=50 (repeatable)",
    )
    parser.add_argument(
        "--mode",
        choices=("sequential", "parallel"),
        default="sequential",
        help="sequential (paper: each window starts from the previous one) or "
        "parallel (all windows at once from the initialisation, reconciled)",
    )
    parser.add_argument(
        "--parallel-chunk",
        type=int,
        default=8,
        help="windows solved per call in parallel mode (bounds memory; default 8)",
    )
    parser.add_argument(
        "--meshes",
        choices=("none", "ply", "obj"),
        default="none",
        help="also write posed hand meshes and object points per frame",
    )
    parser.add_argument(
        "--restart",
        action="store_true",
        help="discard checkpoints of an earlier run instead of resuming",
    )
    parser.add_argument(
        "--float64", action="store_true", help="compute in float64 (default float32, as on GPUs)"
    )
    parser.add_argument(
        "--cpu-devices",
        type=int,
        default=1,
        metavar="N",
        help="split the CPU into N JAX devices; with --mode parallel (or several sequences) "
        "windows then run side by side, one per core (default 1)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    online = parser.add_argument_group("online tracking (docs/ONLINE.md)")
    online.add_argument(
        "--online",
        action="store_true",
        help="replay one SEQ_DIR frame by frame through the online tracker: one JSON line per "
        "frame in OUT/online.jsonl as soon as it is ready, OUT/result.npz at the end",
    )
    online.add_argument(
        "--follow",
        action="store_true",
        help="with --online: SEQ_DIR is a stream folder another process is writing; wait for "
        "each new frame until its END file appears",
    )
    online.add_argument(
        "--idle-timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="with --follow: give up after waiting S seconds for a frame (default 30)",
    )
    add_compile_cache_option(parser)
    parser.set_defaults(func=run)


def _print_report(seq: str, report) -> None:
    """A sequence's problems and warnings, one line each."""
    from ._validate import problem_line

    if report.problems:
        print(f"{seq}: INVALID, {len(report.problems)} problem(s)")
        for problem in report.problems:
            print(problem_line(seq, problem))
    for warning in report.warnings:
        print(f"warning: {problem_line(seq, warning).strip()}")


def check_out_folder(out: Path) -> None:
    """Refuse an OUT that is a file or cannot be written, before any compute."""
    import os

    from ._errors import CliError

    if out.exists() and not out.is_dir():
        raise CliError(f"--out {out}: exists and is not a folder; choose a folder")
    probe = out
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise CliError(f"--out {out}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise CliError(f"--out {out}: {probe} is not writable; choose another --out")


def run(args: argparse.Namespace) -> int:
    from ._errors import CliError

    if args.parallel_chunk < 1:
        raise CliError(f"--parallel-chunk must be at least 1, got {args.parallel_chunk}")
    if args.cpu_devices < 1:
        raise CliError(f"--cpu-devices must be at least 1, got {args.cpu_devices}")
    if args.preset is not None:
        from ..config import preset_path

        if args.config is not None:
            raise CliError("--preset and --config name two configs; give one (or --set)")
        args.config = preset_path(args.preset)  # an unknown name: one line (ConfigError)
    names = [Path(s).resolve().name for s in args.sequences]
    if len(set(names)) != len(names):
        raise CliError("two SEQ_DIRs have the same folder name; their results would collide")
    check_out_folder(args.out)
    apply_compile_cache(args)

    import jax

    if args.cpu_devices != 1:
        from ..runtime import use_cpu_devices

        use_cpu_devices(args.cpu_devices)
    if args.float64:
        jax.config.update("jax_enable_x64", True)
    import numpy as np
    from tqdm import tqdm

    from ..config import load_config
    from ..formats import check_sequence
    from ..tracker import SequenceTracker, publish_outputs, track_sequences

    config = load_config(args.config, args.overrides)
    if args.online or args.follow:
        return _run_online(args, config)
    bad = False
    for seq in args.sequences:
        report = check_sequence(seq)
        _print_report(seq, report)
        bad = bad or bool(report.problems)
    if bad:
        return 2
    several = len(args.sequences) > 1
    outs = [args.out / n if several else args.out for n in names]
    args.resume_hint = (
        "finished windows are checkpointed; the same command resumes where it stopped"
    )
    trackers = []
    try:
        for s, o in zip(args.sequences, outs, strict=True):
            trackers.append(SequenceTracker(s, o, config, mode=args.mode, restart=args.restart))
        total = sum(t.num_windows for t in trackers)
        already = sum(len(t.resume()) for t in trackers)
        for tracker in trackers:
            for note in tracker.notes:
                print(f"note: {note}")
        bar = tqdm(total=total, unit="window", disable=args.quiet, desc="tracking")
        bar.update(already)

        def progress(done: int, _total: int, loss: float) -> None:
            bar.update(done - bar.n)
            bar.set_postfix(loss=f"{loss:.4g}")

        try:
            results = track_sequences(
                trackers, parallel_chunk=args.parallel_chunk, progress=progress
            )
        finally:
            bar.close()
        for tracker, result, out in zip(trackers, results, outs, strict=True):
            meshes = None
            if args.meshes != "none":
                meshes = dict(
                    hand=tracker.models.hand,
                    object_points=np.asarray(tracker.models.object_sog.means),
                    fmt=args.meshes,
                )
            path = publish_outputs(
                out,
                result,
                config,
                extra={
                    "sequence": str(Path(tracker.reader.root).resolve()),
                    "mode": args.mode,
                    "solver": config.optimizer.solver,
                    "resumed_windows": already,
                },
                meshes=meshes,
                run_key=tracker.run_key,
            )
            t = result.timings
            print(
                f"{tracker.reader.root}: {t['windows']} windows in {t['total_seconds']:.1f} s "
                f"-> {path}"
            )
            for k, status in enumerate(result.window_status or []):
                if status != "improved":
                    sl = tracker.window_slice(k)
                    kept = "its initial values" if status != "diverged" else "its best finite step"
                    what = status.replace("_", " ")
                    best = float(np.min(np.asarray(result.loss_history)[k]))
                    print(
                        f"note: window {k} (frames {sl.start}-{sl.stop - 1}) {what}: it keeps "
                        f"{kept}, loss {best:.6g} (result.json window_status)"
                    )
    except OSError as err:
        if not err.filename:  # a write through a file object: name the output folder
            err.filename = f"writing into {args.out}"
        raise
    finally:
        for tracker in trackers:
            tracker.release()
    return 0


def _run_online(args: argparse.Namespace, config) -> int:
    """``--online``: one sequence (or followed stream) through `grag_jax.online`."""
    from ..formats import FormatError, validate_sequence
    from ..online import ONLINE_FILE, track_online

    if len(args.sequences) != 1:
        print(f"error: --online tracks one SEQ_DIR, got {len(args.sequences)}")
        return 2
    source = Path(args.sequences[0])
    if not args.follow and (source / "meta.json").is_file():
        # Missing or unreadable per-frame images are the online tracker's to report per
        # frame (status "partial"); anything else wrong stops here, before any compute.
        frame_dirs = ("rgb/", "masks/", "labels/")
        fatal = [p for p in validate_sequence(source) if not p.file.startswith(frame_dirs)]
        if fatal:
            print(f"{source}: INVALID, {len(fatal)} problem(s)")
            for problem in fatal:
                print(f"  {source}/{problem}")
            return 1

    def on_frame(result) -> None:
        if not args.quiet:
            missing = ",".join(result.missing)
            flag = "" if result.status == "ok" else f" [{result.status}: {missing}]"
            print(f"frame {result.index}: {result.latency_s * 1e3:.0f} ms{flag}", flush=True)

    def on_error(position: int, err: Exception) -> None:
        print(f"frame at stream position {position}: skipped: {err}", flush=True)

    try:
        summary = track_online(
            source,
            args.out,
            config,
            follow=args.follow,
            idle_timeout_s=args.idle_timeout,
            on_frame=on_frame,
            on_error=on_error,
        )
    except (FormatError, TimeoutError, ValueError) as err:
        print(f"error: {err}")
        return 1
    t = summary["timings"]
    print(
        f"{source}: {summary['frames']} frames online ({summary['statuses']}), latency p50 "
        f"{t['latency_ms_p50']:.0f} ms, p95 {t['latency_ms_p95']:.0f} ms -> "
        f"{args.out / ONLINE_FILE}, {args.out / 'result.npz'}"
    )
    return 0
