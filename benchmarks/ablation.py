"""The ablation table: the synthetic suite tracked with each term (or variant) switched off.

    python benchmarks/ablation.py --suite DIR --out RUNS [--mode parallel] [--cpu-devices 2]
        [--only NAME ...] [--configs full no_sog ...] [--set key=value ...]

``--suite DIR`` holds the suite's sequences (``benchmarks/suite.py --out DIR`` generates them).
Each configuration of :data:`CONFIGS` tracks every sequence into ``RUNS/<config>/<name>`` and is
scored with ``grag_jax.evaluation``; finished runs are reused (delete a folder to redo it).
Prints the table in the shape of the paper's Table 3 (mean over sequences of CD_h, MPJPE,
MRRPE, object rotation, translation and scale error, contact deviation, penetration depth and
the hand's acceleration error, and the tracking time per configuration)
and writes ``RUNS/ablation.json`` with the per-sequence figures. The initialisation is the
first row.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

#: name -> (description, config overrides): the paper's ablations and our variants.
CONFIGS: dict[str, tuple[str, list[str]]] = {
    "full": ("full objective (defaults)", []),
    "no_sog": ("w/o SoG", ["terms.sog=false"]),
    "no_silhouette": ("w/o silhouette", ["terms.silhouette=false"]),
    "no_depth": ("w/o depth", ["terms.depth=false"]),
    "no_contact": ("w/o contact", ["terms.contact=false"]),
    "no_contact_cues": (
        "w/o contact cues (the contact term and the depth coupling)",
        ["terms.contact=false", "terms.depth_coupling=false"],
    ),
    "no_depth_coupling": (
        "w/o the depth term's contact coupling",
        ["terms.depth_coupling=false"],
    ),
    "contact_closest_tenth": (
        "contact pulls the closest 10 % of the zone onto the surface (the previous default)",
        ["terms.contact_fraction=0.1", "terms.contact_margin=0"],
    ),
    "paper_contact_zone": (
        "contact pulls the whole zone onto the surface (the paper's mean)",
        ["terms.contact_fraction=1", "terms.contact_margin=0"],
    ),
    "no_joints2d": ("w/o 2D joints", ["terms.joints2d=false"]),
    "paper_joints2d": ("the paper's 2D joint weight (0.5)", ["weights.joints2d=0.5"]),
    "paper_contact": (
        "contact pulls the object too (the paper's joint form)",
        ["terms.contact_moves_object=true"],
    ),
    "no_penetration": ("contact without penetration", ["weights.penetration=0"]),
    "no_contact_filter": (
        "contact flags as given (no 3-frame median)",
        ["terms.contact_filter=1"],
    ),
    "contact_margin": (
        "contact pulls only beyond 5 mm from the surface",
        ["terms.contact_margin=0.005"],
    ),
    "metric_depth": (
        "the depth map read as metric (no depth-scale variable, the paper's reading)",
        ["optimizer.lr_depth_scale=0"],
    ),
    "paper_hand_scale": (
        "the hand scale optimised too (the paper's rate 2e-4)",
        ["optimizer.lr_hand_scale=2e-4"],
    ),
    "no_smoothness": ("w/o smoothness", ["terms.smoothness=false"]),
    "paper_smoothness": (
        "the paper's smoothness (translations and object rotation; no hand pose terms)",
        ["weights.hand_articulation_smoothness=0", "weights.hand_orientation_smoothness=0"],
    ),
    "hand_depth_window": (
        "the hand's depth over its visible surface (1 cm window)",
        ["terms.depth_window=0.01"],
    ),
    "self_occlusion": (
        "depth without points hidden by their own shape",
        ["terms.self_occlusion=true"],
    ),
    "no_self_occlusion": (
        "depth over every front-facing point",
        ["terms.self_occlusion=false"],
    ),
    "depth_holds_hand_pose": (
        "depth term moves the hand's translation only",
        ["terms.depth_articulation=false"],
    ),
    "no_contour_offset": (
        "silhouette on the contour Gaussians (no outline offset)",
        ["terms.contour_offset=false"],
    ),
    "no_visibility_gate": ("w/o visibility gate", ["terms.visibility_gate=false"]),
    "anisotropic": ("anisotropic SoG", ["terms.anisotropic=true"]),
    "exact_knn": ("exact kNN instead of the neighbour table", ["terms.knn_mode=exact"]),
    "paper_depth": (
        "the paper's literal depth coupling",
        ["terms.depth_mode=paper", "terms.coupling_moves_object=true"],
    ),
    "paper_coupling": (
        "the depth coupling pulls the object too (the paper's joint form)",
        ["terms.coupling_moves_object=true"],
    ),
    "paper_depth_no_contact": (
        "the paper's literal depth coupling, w/o contact",
        ["terms.depth_mode=paper", "terms.coupling_moves_object=true", "terms.contact=false"],
    ),
    "no_depth_slope": (
        "w/o the depth slope (the depth term's medians alone, the paper's)",
        ["terms.depth_slope=false"],
    ),
    "paper_depth_rotation": (
        "the depth term's gradient reaches the rotation (the paper's)",
        ["terms.depth_rotation=true"],
    ),
    "self_sog": (
        "E_t / sum E_ii, both sides of the object (the previous default)",
        ["sog.normalisation=self", "sog.facing=false"],
    ),
    "no_facing": ("E_t with the object's far side", ["sog.facing=false"]),
    "rgb_colour": ("the colour kernel on RGB (the paper's)", ["sog.colour_space=rgb"]),
    "no_candidates": ("w/o pose candidates", ["window.pose_candidates=false"]),
    "hand_outline_grid": (
        "the hand's silhouette on every footprint-outline vertex (the previous test)",
        ["terms.hand_outline=grid"],
    ),
    "no_hold_unseen": (
        "a hand the images do not show left to the smoothness term",
        ["window.hold_unseen_hand=false"],
    ),
}

METRICS = (
    ("cd_h_sq_cm2", "CDh[cm2]", "{:.2f}"),
    ("mpjpe_mm", "MPJPE[mm]", "{:.2f}"),
    ("mrrpe_ho_mm", "MRRPE[mm]", "{:.1f}"),
    ("rot_err_deg", "Rot[deg]", "{:.2f}"),
    ("trans_err_mm", "Trans[mm]", "{:.1f}"),
    ("scale_err_pct", "Scale[%]", "{:.1f}"),
    ("cdev_mm", "CDev[mm]", "{:.1f}"),
    ("pen_mm", "PenD[mm]", "{:.2f}"),
    ("acc_h_ms2", "ACCh[m/s2]", "{:.2f}"),
)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", required=True, help="folder with the suite's sequences")
    parser.add_argument("--out", required=True, help="folder for the runs and ablation.json")
    parser.add_argument("--mode", default="parallel", choices=("sequential", "parallel"))
    parser.add_argument("--cpu-devices", type=int, default=1)
    parser.add_argument("--only", nargs="*", default=None, help="suite entries to use")
    parser.add_argument("--configs", nargs="*", default=None, help=f"of {sorted(CONFIGS)}")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--icp-starts", type=int, default=0)
    args = parser.parse_args(argv)

    if args.cpu_devices != 1:
        from grag_jax.runtime import use_cpu_devices

        use_cpu_devices(args.cpu_devices)
    import numpy as np
    from suite import SUITE, track_into

    from grag_jax.evaluation import evaluate_sequence, load_result, result_from_initialisation

    names = [e.name for e in SUITE if args.only is None or e.name in args.only]
    seqs = {
        n: Path(args.suite) / n for n in names if (Path(args.suite) / n / "meta.json").is_file()
    }
    missing = sorted(set(names) - set(seqs))
    if missing:
        print(f"not in {args.suite} (run benchmarks/suite.py --out {args.suite}): {missing}")
    configs = args.configs or list(CONFIGS)
    unknown = sorted(set(configs) - set(CONFIGS))
    if unknown:
        print(f"unknown configurations {unknown}; choose from {sorted(CONFIGS)}")
        return 2
    out = Path(args.out)
    score = lambda r, s: evaluate_sequence(r, s, icp_random_starts=args.icp_starts)["summary"]
    table = {"init": {n: score(result_from_initialisation(s), s) for n, s in seqs.items()}}
    seconds = {"init": 0.0}
    for name in configs:
        rows, spent = {}, 0.0
        for seq_name, seq in seqs.items():
            run = out / name / seq_name
            if not (run / "result.npz").is_file():
                t0 = time.perf_counter()
                track_into(seq, run, args.mode, args.overrides + CONFIGS[name][1])
                spent += time.perf_counter() - t0
            rows[seq_name] = score(load_result(run), seq)
        table[name], seconds[name] = rows, spent
        print(f"{name}: {len(rows)} sequences, {spent:.0f} s of tracking", flush=True)

    head = f"{'configuration':42s}" + "".join(f"{h:>11s}" for _, h, _ in METRICS) + "   time[s]"
    lines = [head, "-" * len(head)]
    means = {}
    for name, rows in table.items():
        means[name] = {k: float(np.mean([r[k] for r in rows.values()])) for k, _, _ in METRICS}
        label = "initialisation" if name == "init" else CONFIGS[name][0]
        cells = "".join(f"{fmt.format(means[name][k]):>11s}" for k, _, fmt in METRICS)
        lines.append(f"{label:42s}{cells}{seconds[name]:10.0f}")
    text = "\n".join(lines)
    print(text)
    out.mkdir(parents=True, exist_ok=True)
    report = {
        "benchmark": "ablation",
        "units": {k: h for k, h, _ in METRICS} | {"time": "s of tracking, compile included"},
        "mode": args.mode,
        "overrides": args.overrides,
        "sequences": list(seqs),
        "mean": means,
        "per_sequence": table,
        "tracking_seconds": seconds,
        "table": text,
    }
    (out / "ablation.json").write_text(json.dumps(report, indent=2, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
