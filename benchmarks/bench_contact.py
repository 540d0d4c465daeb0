"""Mask-proximity contact fallback vs ground-truth contact on the synthetic suite.

For each synthetic sequence (``grag_jax.synth``: objects x occlusion x seeds x camera motion)
the fallback flag (dilate hand and object masks with a k x k max-pool, contact where
they overlap) is compared with the ground-truth contact stored in ``gt/gt.npz`` (minimum
hand-to-object surface distance below ``grag_jax.synth.CONTACT_THRESHOLD``). The synthetic
masks are exact (rendered), so segmentation error is simulated here: with ``--mask-jitter J``
each mask of each frame is independently eroded or dilated by a random 0..J pixels. Reported
per jitter level and kernel size: F1 and balanced accuracy pooled over all frames, the per-sequence
means, and the kernel that maximises balanced accuracy (the paper tunes the dilation that way).
Also the runtime of the fallback per frame (compile separated from steady state).

Prints one JSON object to stdout. ``--quick`` runs a smaller suite.
"""

from __future__ import annotations

import argparse
import itertools
import json
import tempfile
import time
from pathlib import Path

import numpy as np


def _suite(quick: bool):
    objects = ["printed_box", "bottle", "mug"]
    occlusions = ["light", "heavy"]
    seeds = [0] if quick else [0, 1]
    cameras = ["static", "handheld"]
    for i, (obj, occ, seed) in enumerate(itertools.product(objects, occlusions, seeds)):
        yield dict(object=obj, occlusion=occ, seed=seed, camera=cameras[i % 2])


def _jitter(masks: np.ndarray, pixels: int, rng: np.random.Generator) -> np.ndarray:
    """Erode or dilate each frame's mask by a random 0..pixels (square structuring element)."""
    from grag_jax.stages import dilate_mask

    if pixels == 0:
        return masks
    out = []
    for m in masks:
        r = int(rng.integers(-pixels, pixels + 1))
        k = 2 * abs(r) + 1
        if r > 0:
            m = np.asarray(dilate_mask(m, k))
        elif r < 0:
            m = ~np.asarray(dilate_mask(~m, k))
        out.append(m)
    return np.stack(out)


def _timing(hand: np.ndarray, obj: np.ndarray, kernel: int) -> dict:
    import jax

    from grag_jax.stages import contact_from_masks

    fn = jax.jit(lambda a, b: contact_from_masks(a, b, kernel_size=kernel))
    t0 = time.perf_counter()
    fn(hand, obj).block_until_ready()
    compile_s = time.perf_counter() - t0
    runs = []
    for _ in range(5):
        t0 = time.perf_counter()
        fn(hand, obj).block_until_ready()
        runs.append(time.perf_counter() - t0)
    return {
        "frames": int(hand.shape[0]),
        "height": int(hand.shape[1]),
        "width": int(hand.shape[2]),
        "kernel": kernel,
        "compile_s": compile_s,
        "steady_ms_per_frame": 1e3 * min(runs) / hand.shape[0],
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="smaller suite (6 sequences)")
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--width", type=int, default=160)
    parser.add_argument("--height", type=int, default=120)
    parser.add_argument("--kernels", type=int, nargs="+", default=[3, 5, 7, 9, 11, 15])
    parser.add_argument(
        "--mask-jitter",
        type=int,
        nargs="+",
        default=[0, 2],
        help="max random erosion/dilation of each mask, pixels",
    )
    parser.add_argument("--workdir", default=None, help="where sequences are generated")
    args = parser.parse_args(argv)

    from grag_jax.formats import open_sequence
    from grag_jax.stages import binary_scores, contact_from_masks
    from grag_jax.synth import CONTACT_THRESHOLD, SynthConfig, generate_sequence

    work = Path(args.workdir or tempfile.mkdtemp(prefix="bench_contact_"))
    t_start = time.perf_counter()
    sequences = []
    for spec in _suite(args.quick):
        cfg = SynthConfig(
            num_frames=args.frames, width=args.width, height=args.height, noise="none", **spec
        )
        name = f"{spec['object']}_{spec['occlusion']}_s{spec['seed']}_{spec['camera']}"
        reader = open_sequence(generate_sequence(cfg, work / name, overwrite=True))
        batch = reader.frames(0, reader.num_frames)
        sequences.append((name, batch.hand_mask, batch.object_mask, reader.ground_truth().contact))
    rng = np.random.default_rng(0)
    results = {}
    for jitter in args.mask_jitter:
        preds = {k: [] for k in args.kernels}
        per_seq = {k: [] for k in args.kernels}
        truth = []
        for _, hand, obj, gt in sequences:
            hand = _jitter(hand, jitter, rng)
            obj = _jitter(obj, jitter, rng)
            truth.append(gt)
            for k in args.kernels:
                flags = np.asarray(contact_from_masks(hand, obj, kernel_size=k))
                preds[k].append(flags)
                per_seq[k].append(binary_scores(flags, gt))
        gt_all = np.concatenate(truth)
        by_kernel = {}
        for k in args.kernels:
            pooled = binary_scores(np.concatenate(preds[k]), gt_all)
            by_kernel[str(k)] = {
                "f1": pooled["f1"],
                "balanced_accuracy": pooled["balanced_accuracy"],
                "precision": pooled["precision"],
                "recall": pooled["recall"],
                "accuracy": pooled["accuracy"],
                "mean_sequence_f1": float(np.mean([s["f1"] for s in per_seq[k]])),
                "mean_sequence_balanced_accuracy": float(
                    np.mean([s["balanced_accuracy"] for s in per_seq[k]])
                ),
            }
        best = max(args.kernels, key=lambda k: by_kernel[str(k)]["balanced_accuracy"])
        results[f"jitter_{jitter}px"] = {
            "sequences": len(sequences),
            "frames": int(gt_all.size),
            "contact_fraction": float(gt_all.mean()),
            "by_kernel": by_kernel,
            "best_kernel_by_balanced_accuracy": best,
        }
    last_masks = (sequences[-1][1], sequences[-1][2]) if sequences else None
    timing = _timing(*last_masks, kernel=3) if last_masks is not None else None
    print(
        json.dumps(
            {
                "benchmark": "contact_mask_proximity",
                "units": {"f1": "fraction", "balanced_accuracy": "fraction", "time": "s / ms"},
                "ground_truth": (
                    f"min hand-object distance < {CONTACT_THRESHOLD * 1e3:.1f} mm (synth)"
                ),
                "image_size": [args.height, args.width],
                "frames_per_sequence": args.frames,
                "results": results,
                "timing_kernel3": timing,
                "total_wall_s": time.perf_counter() - t_start,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
