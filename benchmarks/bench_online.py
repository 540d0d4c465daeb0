"""Online tracking on suite sequences: latency per frame, frames per second, accuracy.

    python benchmarks/bench_online.py --suite DIR [--only NAME ...] [--out OUT]
        [--offline OFFLINE_DIR] [--set key=value ...] [--json FILE]

``DIR`` holds suite sequences (``python benchmarks/suite.py --out DIR --only ...``). Each
sequence is replayed frame by frame through `grag_jax.online.track_online` (warmed up first:
the compile time is reported separately), into ``OUT/<name>``. Latency is a frame's own
processing, its host preprocessing plus its window solve (arrival to result while the tracker
keeps up); p50/p95/max pool every frame of every sequence (a stream's first frame, solved
``online.first_frame_solves`` times, is its max; ``latency_ms_after_first`` leaves it out).
Frames per second is the stream's throughput (preprocessing of the next frame overlapped
with the current solve), over the whole stream and from its first result on (the target
is checked on the latter: the first frame is a one-off start).

Accuracy: mean CD_h (HOLD's hand-relative object Chamfer, cm^2) of the initialisation, of
offline sequential tracking (``OFFLINE_DIR/<name>/result.npz``, e.g. written by
``suite.py --results OFFLINE_DIR --track``; tracked here when missing), of the online result
(each frame's latest revision) and of the causal online estimate (each frame when it was the
newest). The targets of the issue are checked and the JSON says by how much each is met or
missed. Runs unchanged on a GPU (JAX picks the device).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", type=Path, required=True, help="folder of suite sequences")
    parser.add_argument("--only", nargs="*", default=None, help="sequence names (default all)")
    parser.add_argument("--out", type=Path, default=ROOT / "bench_output" / "online")
    parser.add_argument("--offline", type=Path, default=None, help="offline results folder")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--icp-starts", type=int, default=8)
    parser.add_argument("--json", type=Path, default=None, help="also write the JSON here")
    args = parser.parse_args(argv)

    import jax

    from grag_jax.config import load_config
    from grag_jax.evaluation import evaluate_sequence, load_result, result_from_initialisation
    from grag_jax.online import ONLINE_FILE, track_online
    from grag_jax.tracker import track_sequence, write_result

    config = load_config(overrides=args.overrides)
    names = args.only or sorted(p.parent.name for p in args.suite.glob("*/meta.json"))
    offline_dir = args.offline or args.out / "offline"
    latencies, later, prepares, solves, per_seq = [], [], [], [], {}
    cdh = {"init": [], "offline": [], "online": [], "online_causal": []}
    for name in names:
        seq = args.suite / name
        out = args.out / name
        summary = track_online(seq, out, config)
        lines = [json.loads(s) for s in (out / ONLINE_FILE).read_text().splitlines()]
        frames = [r for r in lines if r.get("status") != "error"]
        latencies += [r["latency_s"] for r in frames]
        later += [r["latency_s"] for r in frames[1:]]
        prepares += [r["prepare_s"] for r in frames]
        solves += [r["solve_s"] for r in frames]
        offline = offline_dir / name
        if not (offline / "result.npz").is_file():
            base = load_config(overrides=args.overrides)
            result = track_sequence(seq, offline, base, restart=True)
            write_result(offline, result, base, extra={"sequence": str(seq)})

        def score(result, seq=seq):
            report = evaluate_sequence(result, seq, icp_random_starts=args.icp_starts)
            return report["summary"]["cd_h_sq_cm2"]

        row = {
            "init": score(result_from_initialisation(seq)),
            "offline": score(load_result(offline)),
            "online": score(load_result(out)),
            "online_causal": score(load_result(out / "causal")),
        }
        for key, value in row.items():
            cdh[key].append(value)
        per_seq[name] = {
            "frames": summary["frames"],
            "statuses": summary["statuses"],
            "frames_per_second": summary["timings"]["frames_per_second"],
            "frames_per_second_after_first": summary["timings"]["frames_per_second_after_first"],
            "first_frame_latency_ms": summary["timings"]["first_frame_latency_ms"],
            "compile_seconds": summary["timings"]["compile_seconds"],
            "cd_h_sq_cm2": row,
        }
        print(f"{name}: {json.dumps(per_seq[name])}", flush=True)

    ms = lambda values, q: float(np.percentile(values, q) * 1e3)
    lat = np.asarray(latencies)
    fps = float(np.mean([v["frames_per_second"] for v in per_seq.values()]))
    fps_later = float(np.mean([v["frames_per_second_after_first"] for v in per_seq.values()]))
    mean = {k: float(np.mean(v)) for k, v in cdh.items()}
    targets = {
        # The stream's rate once it runs: its first frame is solved
        # online.first_frame_solves times, a one-off start (reported beside it).
        "fps_at_least_5": {"value": fps_later, "target": 5.0, "met": fps_later >= 5.0},
        "latency_p95_under_300_ms": {
            "value": ms(lat, 95),
            "target": 300.0,
            "met": ms(lat, 95) < 300.0,
        },
        "cd_h_within_25pct_of_offline": {
            "value": mean["online"] / mean["offline"],
            "target": 1.25,
            "met": mean["online"] <= 1.25 * mean["offline"],
        },
        "cd_h_at_most_0.3x_init": {
            "value": mean["online"] / mean["init"],
            "target": 0.3,
            "met": mean["online"] <= 0.3 * mean["init"],
        },
    }
    report = {
        "device": str(jax.devices()[0]),
        "backend": jax.default_backend(),
        "config": {
            "online.window": config.online.window,
            "online.steps": config.online.steps,
            "overrides": args.overrides,
        },
        "sequences": per_seq,
        "latency_ms": {
            "p50": ms(lat, 50),
            "p95": ms(lat, 95),
            "max": float(lat.max() * 1e3),
            "frames": int(lat.size),
        },
        "prepare_ms": {"p50": ms(prepares, 50), "p95": ms(prepares, 95)},
        "solve_ms": {"p50": ms(solves, 50), "p95": ms(solves, 95)},
        "frames_per_second": fps,
        "frames_per_second_after_first": fps_later,
        "latency_ms_after_first": {"p50": ms(later, 50), "p95": ms(later, 95)},
        "compile_seconds_mean": float(np.mean([v["compile_seconds"] for v in per_seq.values()])),
        "mean_cd_h_sq_cm2": mean,
        "targets": targets,
        "units": {
            "latency_ms": "milliseconds per frame (preprocessing + solve), after warm-up",
            "cd_h_sq_cm2": "cm^2 (HOLD's squared hand-relative Chamfer)",
        },
    }
    text = json.dumps(report, indent=2)
    print(text)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
