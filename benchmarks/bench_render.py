"""Rendering speed of the synthetic-data z-buffer renderer (CPU), as JSON on stdout.

    python benchmarks/bench_render.py [--object 006_mustard_bottle] [--repeats 5]

Renders frames of a synthetic scene (object + hand + backdrop) at 640x480 and reports the
minimum and median wall time per frame; scene construction (grasp search, JIT compilation of
the hand) is timed separately.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument(
        "--object", default=None, help="object (default: a YCB scan when present, else printed_box)"
    )
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)

    import numpy as np

    from grag_jax.synth import SynthConfig, build_scene, render_frame, ycb_object_ids

    obj = args.object or (
        "006_mustard_bottle" if "006_mustard_bottle" in ycb_object_ids() else "printed_box"
    )
    cfg = SynthConfig(
        object=obj, num_frames=max(args.repeats, 2), width=args.width, height=args.height
    )
    t0 = time.perf_counter()
    scene = build_scene(cfg)
    t_scene = time.perf_counter() - t0
    times = []
    for i in range(args.repeats):
        t = time.perf_counter()
        r = render_frame(scene, i)
        times.append(time.perf_counter() - t)
    print(
        json.dumps(
            {
                "benchmark": "render",
                "object": obj,
                "object_faces": int(len(scene.obj.faces)),
                "hand_faces": int(len(scene.hand_model.faces)),
                "image": f"{args.width}x{args.height}",
                "scene_build_s": round(t_scene, 3),
                "render_min_s": round(min(times), 4),
                "render_median_s": round(float(np.median(times)), 4),
                "object_pixels": int(r.mask(1).sum()),
                "hand_pixels": int(r.mask(2).sum()),
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
