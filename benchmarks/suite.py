"""The synthetic benchmark suite: a fixed list of sequences, generated on demand, and a runner.

    python benchmarks/suite.py --out bench_output/suite            # generate + init-vs-GT table
    python benchmarks/suite.py --out DIR --quick                   # 320x240, a third of the frames
    python benchmarks/suite.py --out DIR --size 1280x960 ...       # the same scenes, other size
    python benchmarks/suite.py --out DIR --results RESULTS_DIR     # also score tracker outputs
    python benchmarks/suite.py --out DIR --results RESULTS_DIR --track [--mode parallel]
                                                                    # track first, then score
    python benchmarks/suite.py --out DIR_EXACT --noise none ...     # the exact-inputs variant
    python benchmarks/suite.py --out DIR_HELD --seed-offset 1000 ...  # a held-out draw
    python benchmarks/suite.py --out DIR_MASKS --mask-noise 2 ...   # with a segmenter's errors
    python benchmarks/suite.py --out DIR_OCC --occluded-joints 12 ...  # occluded joints guessed
    python benchmarks/suite.py --bimanual --out DIR_BI ...          # the two-hand suite
    python benchmarks/suite.py --held-out-objects --out DIR_HO ...  # objects the suite lacks

Sequences are written to ``DIR/<name>`` only when missing (the suite is deterministic: a seed per
sequence), never committed. YCB entries need ``../shared/assets/ycb`` and are skipped, with a
note, when it is absent. ``--results`` expects ``RESULTS_DIR/<name>/result.npz``.

``--bimanual`` runs the two-hand suite instead (`grag-jax synth --hands both`: a handover, a
two-hand carry and a hold-and-twist): every metric per hand and combined, plus the MRRPE
between the hands (`grag_jax.evaluation.evaluate_hands`). A single-hand result (what the
tracker gives today: the ``hand_side`` hand, the other hand's mask hiding the object) is
scored for its hand, the other hand's row keeping the initialisation's figures.

``--held-out-objects`` runs the YCB scans that no other entry uses (the power drill, a large
object with a handle; the scissors, thin and flat), so that no default is tuned to the
suite's objects alone; it needs ``../shared/assets/ycb``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


@dataclass(frozen=True)
class SuiteEntry:
    name: str
    object: str
    frames: int
    camera: str
    occlusion: str
    noise: str
    seed: int
    ycb: bool = False
    scenario: str | None = None  # two hands (`SynthConfig.scenario`) when set


#: The fixed suite: procedural and YCB objects, short (30) and long (120 frames = 12 s at
#: 10 fps), static and moving cameras, light and heavy occlusion.
SUITE: tuple[SuiteEntry, ...] = (
    SuiteEntry("box_static_light", "printed_box", 30, "static", "light", "medium", 101),
    SuiteEntry("bottle_orbit_heavy", "bottle", 30, "orbit", "heavy", "medium", 102),
    SuiteEntry("mug_handheld_light", "mug", 120, "handheld", "light", "medium", 103),
    SuiteEntry(
        "cracker_static_heavy", "003_cracker_box", 30, "static", "heavy", "medium", 201, True
    ),
    SuiteEntry(
        "mustard_orbit_light", "006_mustard_bottle", 120, "orbit", "light", "medium", 202, True
    ),
    SuiteEntry(
        "bleach_handheld_heavy", "021_bleach_cleanser", 30, "handheld", "heavy", "heavy", 203, True
    ),
    SuiteEntry("ycbmug_static_light", "025_mug", 30, "static", "light", "light", 204, True),
    SuiteEntry("banana_orbit_heavy", "011_banana", 30, "orbit", "heavy", "medium", 205, True),
)

#: The two-hand suite: each bimanual scenario on procedural objects and YCB scans, static and
#: moving cameras, light and heavy occlusion.
BIMANUAL_SUITE: tuple[SuiteEntry, ...] = (
    SuiteEntry("handover_bottle", "bottle", 30, "orbit", "light", "medium", 301, False, "handover"),
    SuiteEntry("carry_box", "printed_box", 30, "static", "heavy", "medium", 302, False, "carry"),
    SuiteEntry(
        "twist_mustard", "006_mustard_bottle", 30, "handheld", "light", "medium", 303, True, "twist"
    ),
    SuiteEntry(
        "handover_cracker",
        "003_cracker_box",
        30,
        "static",
        "heavy",
        "medium",
        304,
        True,
        "handover",
    ),
)


#: Objects that no entry above uses, as a check that nothing is tuned to the suite's objects:
#: the YCB power drill (large, a handle and a battery block) and scissors (thin and flat, so
#: their outline changes most as they turn), each with a static and a moving camera.
HELD_OUT_OBJECT_SUITE: tuple[SuiteEntry, ...] = (
    SuiteEntry(
        "scissors_handheld_light", "037_scissors", 30, "handheld", "light", "medium", 401, True
    ),
    SuiteEntry("drill_orbit_heavy", "035_power_drill", 30, "orbit", "heavy", "medium", 402, True),
    SuiteEntry("drill_static_light", "035_power_drill", 30, "static", "light", "heavy", 403, True),
    SuiteEntry("scissors_static_heavy", "037_scissors", 30, "static", "heavy", "medium", 404, True),
)


def generate(
    entry: SuiteEntry,
    out: Path,
    *,
    width: int,
    height: int,
    frames_div: int,
    noise: str | None,
    seed_offset: int = 0,
    mask_noise: float = 0.0,
    occluded_joints: float = 0.0,
) -> Path:
    from grag_jax.synth import (
        SynthConfig,
        generate_sequence,
        with_mask_noise,
        with_occluded_joints,
    )

    path = out / entry.name
    if (path / "meta.json").is_file():
        return path
    cfg = SynthConfig(
        object=entry.object,
        num_frames=max(8, entry.frames // frames_div),
        width=width,
        height=height,
        camera=entry.camera,
        occlusion=entry.occlusion,
        noise=with_occluded_joints(
            with_mask_noise(entry.noise if noise is None else noise, mask_noise), occluded_joints
        ),
        seed=entry.seed + seed_offset,
        hands=None if entry.scenario is None else "both",
        scenario=entry.scenario,
    )
    return generate_sequence(cfg, path)


def score(seq: Path, result: Path | None, icp_starts: int) -> dict:
    """The evaluation report of ``result`` (None: the initialisation) on ``seq``.

    A two-hand sequence is scored per hand (`evaluate_hands`); a single-hand result on it
    counts for its ``hand_side`` hand, the other hand keeping its initialisation.
    """
    from grag_jax.evaluation import (
        evaluate_hands,
        evaluate_sequence,
        load_hand_results,
        load_result,
        result_from_initialisation,
        results_from_initialisation,
    )
    from grag_jax.formats import open_sequence

    reader = open_sequence(seq)
    if len(reader.hands) == 1:
        state = result_from_initialisation(seq) if result is None else load_result(result)
        return evaluate_sequence(state, seq, icp_random_starts=icp_starts)
    states = results_from_initialisation(seq)
    if result is not None:
        tracked = load_hand_results(result, side=reader.meta.hand_side)
        # A single-hand result moved the object: the other hand's row sees the tracked object.
        obj = next(iter(tracked.values()))
        shared = {k: getattr(obj, k) for k in ("object_R", "object_t", "object_scale")}
        states = {
            s: replace(st, **shared, object_points=obj.object_points) for s, st in states.items()
        }
        states.update(tracked)
    return evaluate_hands(states, seq, icp_random_starts=icp_starts)


def report_rows(label: str, report: dict) -> dict:
    """Table rows of one report: its summary, and each hand's first for a two-hand one."""
    rows = {f"{label} [{s}]": r for s, r in report.get("per_hand", {}).items()}
    rows[f"{label} [combined]" if rows else label] = report["summary"]
    return rows


def track_into(
    seq: Path, out: Path, mode: str, overrides: list[str], preset: str = "default"
) -> dict:
    """Track ``seq`` with a preset's settings (the paper's by default) plus overrides into
    ``out``; return timings."""
    from grag_jax.config import load_config, preset_path
    from grag_jax.tracker import track_sequence, write_result

    config = load_config(preset_path(preset), overrides)
    result = track_sequence(seq, out, config, mode=mode, restart=True)
    write_result(out, result, config, extra={"sequence": str(seq), "mode": mode})
    print(
        f"{seq.name}: tracked {result.timings['windows']} windows in "
        f"{result.timings['total_seconds']:.1f} s",
        flush=True,
    )
    return result.timings


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="folder for the generated sequences")
    parser.add_argument("--only", nargs="*", default=None, help="entry names to run")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="320x240 images and a third of the frames (a smoke run)",
    )
    parser.add_argument(
        "--size",
        default=None,
        help="WIDTHxHEIGHT of the generated images instead of 640x480 (the same scenes, "
        "cameras with the same field of view); with --quick the frames are still a third",
    )
    parser.add_argument(
        "--results", default=None, help="folder with <name>/result.npz tracker outputs to score too"
    )
    parser.add_argument("--icp-starts", type=int, default=8)
    parser.add_argument(
        "--noise",
        default=None,
        help="one noise level for every entry instead of its own; 'none' is the exact-inputs "
        "variant (init = truth, exact masks, depth and joints: the fixed-point check). Use "
        "another --out for it",
    )
    parser.add_argument(
        "--mask-noise",
        type=float,
        default=0.0,
        metavar="PX",
        help="segmenter errors on top of each entry's noise level: every mask's outline "
        "wobbles by a smooth field of this std and grows or shrinks by as much per sequence "
        "(pixels). Use another --out for it",
    )
    parser.add_argument(
        "--occluded-joints",
        type=float,
        default=0.0,
        metavar="PX",
        help="a detector's errors on top of each entry's noise level: the 2D joints the image "
        "does not show are detected this far off (std, pixels) at half confidence. Use another "
        "--out for it",
    )
    parser.add_argument(
        "--seed-offset",
        type=int,
        default=0,
        help="added to every entry's seed: a held-out draw of the same suite (other motions, "
        "grasps, errors and asset deformations). Use another --out for it",
    )
    parser.add_argument(
        "--track",
        action="store_true",
        help="run the tracker on each sequence into --results/<name> first",
    )
    parser.add_argument("--mode", default="sequential", choices=("sequential", "parallel"))
    parser.add_argument("--preset", default="default", help="configs/<preset>.toml for --track")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        help="config override for --track (repeatable)",
    )
    parser.add_argument(
        "--cpu-devices", type=int, default=1, help="host devices for --track (see README)"
    )
    parser.add_argument(
        "--bimanual", action="store_true", help="the two-hand suite instead (BIMANUAL_SUITE)"
    )
    parser.add_argument(
        "--held-out-objects",
        action="store_true",
        help="the YCB objects no entry uses instead (HELD_OUT_OBJECT_SUITE)",
    )
    args = parser.parse_args(argv)
    if args.bimanual and args.held_out_objects:
        print("--bimanual and --held-out-objects: choose one suite")
        return 2

    if args.cpu_devices != 1:
        from grag_jax.runtime import use_cpu_devices

        use_cpu_devices(args.cpu_devices)
    from grag_jax.evaluation import format_table, summarise
    from grag_jax.formats import validate_sequence
    from grag_jax.synth import ycb_object_ids

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    width, height, div = (320, 240, 3) if args.quick else (640, 480, 1)
    if args.size is not None:
        try:
            width, height = (int(v) for v in args.size.lower().split("x"))
        except ValueError:
            print(f"--size: expected WIDTHxHEIGHT (e.g. 1280x960), got {args.size!r}")
            return 2
    have_ycb = set(ycb_object_ids())
    suite = (
        BIMANUAL_SUITE
        if args.bimanual
        else HELD_OUT_OBJECT_SUITE
        if args.held_out_objects
        else SUITE
    )
    entries = [e for e in suite if args.only is None or e.name in args.only]
    rows, reports = {}, {"init": [], "result": []}
    for e in entries:
        if e.ycb and e.object not in have_ycb:
            print(f"skip {e.name}: YCB scan {e.object} not found (../shared/assets/ycb)")
            continue
        t0 = time.perf_counter()
        seq = generate(
            e,
            out,
            width=width,
            height=height,
            frames_div=div,
            noise=args.noise,
            seed_offset=args.seed_offset,
            mask_noise=args.mask_noise,
            occluded_joints=args.occluded_joints,
        )
        problems = validate_sequence(seq)
        if problems:
            print(f"{e.name}: invalid sequence: {problems[:3]}")
            return 1
        t_gen = time.perf_counter() - t0
        rep = score(seq, None, args.icp_starts)
        reports["init"].append(rep)
        rows.update(report_rows(f"{e.name} init", rep))
        scored = [rep]
        if args.results is not None:
            rpath = Path(args.results) / e.name
            if args.track:
                track_into(seq, rpath, args.mode, args.overrides, args.preset)
            if (rpath / "result.npz").is_file():
                scored.append(score(seq, rpath, args.icp_starts))
                reports["result"].append(scored[-1])
                rows.update(report_rows(f"{e.name} result", scored[-1]))
        between = " -> ".join(f"{r['mrrpe_hands_mm']:.1f}" for r in scored if "mrrpe_hands_mm" in r)
        extra = f", MRRPE between the hands {between} mm" if between else ""
        print(f"{e.name}: {rep['num_frames']} frames, ready in {t_gen:.1f} s{extra}", flush=True)
    if reports["init"]:
        rows["mean init"] = summarise(reports["init"])
    if reports["result"]:
        rows["mean result"] = summarise(reports["result"])
    table = format_table(rows)
    print(table)
    (out / "suite_report.json").write_text(
        json.dumps(
            {"entries": [replace(e).__dict__ for e in entries], "rows": rows, "table": table},
            indent=2,
            default=float,
        )
        + "\n"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
