"""Where the object silhouette's outline estimate lies against the mask, at the initialisation.

    python benchmarks/contour_offsets.py SEQ [SEQ ...] [--grids 48,64,80] [--set key=value ...]

Run on exact-input sequences (`grag-jax synth --noise none`), the initialisation is the truth,
and an unbiased silhouette term puts its outline on the mask boundary there. For every window
(its frames posed at the initialisation) and every contour grid size this measures, over the
object contour points the silhouette term uses (in front of the camera, not under the hand
mask, with the visibility gate: `grag_jax.objective.object_outline`), the signed distance
of the estimated outline to the mask boundary, ``Phi(u) + d`` (pixels, negative inside;
`outline_offset`): its median, which the L1 term drives to 0,
and how many points lie more than 3 px inside, the sign of holes in the occupancy grid (an
empty cell inside the footprint makes interior Gaussians contour points). Prints a table and
JSON (units: px, counts).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DEEP_PX = 3.0


def offsets(seq: Path, config, grids: list[int], *, normal_reach: int | None = None) -> dict:
    """Per grid: median and mean outline offset (px) and counts, over every window's frames.

    ``normal_reach``: the outline estimate's normal reach (`object_outline`; None: the
    objective's own)."""
    import jax.numpy as jnp

    from grag_jax.geometry import project_points, transform_points
    from grag_jax.objective import (
        object_outline,
        object_pose,
        outline_cell_floor,
        outline_offset,
    )
    from grag_jax.tracker import SequenceTracker

    tracker = SequenceTracker(seq, None, config, mode="parallel")
    gate = config.terms.visibility_gate
    floor = config.terms.contour_min_cell
    reach = {} if normal_reach is None else {"normal_reach": normal_reach}
    found: dict[int, list[np.ndarray]] = {g: [] for g in grids}
    try:
        for k in range(tracker.num_windows):
            task = tracker.task(k, from_init=True)
            d = task.data
            rot, trans, scale = object_pose(task.y0, d.object_rotation_ref)
            points = transform_points(rot, trans, scale * jnp.asarray(task.object_sog.means)[None])
            uv, z, front = project_points(d.intrinsics, d.rotation_wc, d.translation_wc, points)
            radius = scale * jnp.mean(jnp.asarray(task.object_sog.radii))
            for f in np.flatnonzero(np.asarray(d.valid)):
                min_cell = outline_cell_floor(d.intrinsics[f], z[f], front[f], radius, floor)
                for g in grids:
                    # The silhouette term's own points and residuals.
                    keep, depth = object_outline(
                        uv[f],
                        front[f],
                        d.occluder_mask[f],
                        g,
                        visibility_gate=gate,
                        min_cell=min_cell,
                        **reach,
                    )
                    phi = outline_offset(d.object_sdt[f], uv[f], depth)
                    found[g].append(np.asarray(phi)[np.asarray(keep)])
    finally:
        tracker.close()
    out = {}
    for g, parts in found.items():
        phi = np.concatenate(parts) if parts else np.zeros(0)
        out[g] = {
            "median_px": float(np.median(phi)) if phi.size else float("nan"),
            "mean_px": float(np.mean(phi)) if phi.size else float("nan"),
            "points": int(phi.size),
            "deeper_than_3px": int(np.sum(phi < -DEEP_PX)),
        }
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sequences", nargs="+")
    parser.add_argument("--grids", default="48,64,80", help="contour grid sizes, comma-separated")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--json", default=None, help="write the figures here too")
    parser.add_argument(
        "--normal-reach",
        type=int,
        default=None,
        help="cells the outline normal looks across (default: the objective's)",
    )
    args = parser.parse_args(argv)

    from grag_jax.config import ConfigError, load_config

    try:
        grids = [int(g) for g in args.grids.split(",")]
    except ValueError:
        print(
            f"Error: --grids: expected comma-separated integers, got {args.grids!r}",
            file=sys.stderr,
        )
        return 2
    if args.normal_reach is not None and args.normal_reach < 1:
        print(
            f"Error: --normal-reach: expected at least 1, got {args.normal_reach}", file=sys.stderr
        )
        return 2
    if min(grids) < 4:
        print(
            f"Error: --grids: each grid needs at least 4 cells, got {args.grids!r}", file=sys.stderr
        )
        return 2
    try:
        config = load_config(overrides=args.overrides)
    except ConfigError as err:
        print(f"Error: {err}", file=sys.stderr)
        return 2
    report = {"units": {"median_px": "px", "mean_px": "px"}, "sequences": {}}
    header = ("sequence", "grid", "median[px]", "mean[px]", "points", ">3px in")
    print("{:<24} {:>5} {:>11} {:>9} {:>7} {:>8}".format(*header))
    for name in args.sequences:
        seq = Path(name)
        if not (seq / "meta.json").is_file():
            print(f"Error: {seq}: not a sequence folder (no meta.json)", file=sys.stderr)
            return 2
        rows = offsets(seq, config, grids, normal_reach=args.normal_reach)
        report["sequences"][seq.name] = {str(g): r for g, r in rows.items()}
        for g, r in rows.items():
            print(
                f"{seq.name:<24} {g:>5} {r['median_px']:>11.2f} {r['mean_px']:>9.2f} "
                f"{r['points']:>7} {r['deeper_than_3px']:>8}"
            )
    print(json.dumps(report))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
