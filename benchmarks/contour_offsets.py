"""Where the object silhouette's outline estimate lies against the mask, at the initialisation.

    python benchmarks/contour_offsets.py SEQ [SEQ ...] [--grids 48,64,80] [--set key=value ...]
    python benchmarks/contour_offsets.py SEQ [SEQ ...] --hand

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

``--hand``: the same for the hand's silhouette vertices (`grag_jax.objective.hand_outline`,
kept where the term keeps them: in the image, off the object's mask with the visibility
gate), ``Phi(u)`` of the hand mask, for each of the outline's modes (`HAND_OUTLINES`).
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
    return {g: _summary(parts) for g, parts in found.items()}


def _summary(parts: list[np.ndarray]) -> dict:
    phi = np.concatenate(parts) if parts else np.zeros(0)
    return {
        "median_px": float(np.median(phi)) if phi.size else float("nan"),
        "mean_px": float(np.mean(phi)) if phi.size else float("nan"),
        "points": int(phi.size),
        "deeper_than_3px": int(np.sum(phi < -DEEP_PX)),
    }


def hand_offsets(seq: Path, config) -> dict:
    """``Phi`` of the hand mask at the hand silhouette's vertices, every window's frames posed
    at the initialisation, for each of `hand_outline`'s modes (``"grid"``, ``"fan"``,
    ``"exposed"``): median and mean (px) and counts."""
    from grag_jax.geometry import project_points
    from grag_jax.objective import HAND_OUTLINES, hand_outline, hand_world, outline_offset
    from grag_jax.tracker import SequenceTracker

    tracker = SequenceTracker(seq, None, config, mode="parallel")
    hand = tracker.models.hand
    terms = config.terms
    found: dict[str, list[np.ndarray]] = {mode: [] for mode in HAND_OUTLINES}
    try:
        for k in range(tracker.num_windows):
            task = tracker.task(k, from_init=True)
            d = task.data
            verts, _ = hand_world(task.y0, d.hand_orient_ref, hand, task.hand_betas)
            for f in np.flatnonzero(np.asarray(d.valid)):
                cam = (d.intrinsics[f], d.rotation_wc[f], d.translation_wc[f])
                uv, z, front = project_points(*cam, verts[f])
                height, width = d.hand_sdt.shape[1:]
                px = np.rint(np.asarray(uv)).astype(int)
                inside = (px[:, 0] >= 0) & (px[:, 0] < width) & (px[:, 1] >= 0)
                inside &= px[:, 1] < height
                px = np.clip(px, 0, [width - 1, height - 1])
                # The term's own residual: the mask's SDT read bilinearly.
                hand_phi = np.asarray(outline_offset(d.hand_sdt[f], uv))
                if terms.visibility_gate:
                    inside &= np.asarray(d.object_sdt[f])[px[:, 1], px[:, 0]] >= 0
                for name in HAND_OUTLINES:
                    keep = hand_outline(
                        verts[f],
                        uv,
                        front,
                        hand,
                        cam[1],
                        cam[2],
                        terms.hand_contour_grid,
                        mode=name,
                    )
                    found[name].append(hand_phi[np.asarray(keep) & inside])
    finally:
        tracker.close()
    return {name: _summary(parts) for name, parts in found.items()}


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
    parser.add_argument(
        "--hand", action="store_true", help="the hand's silhouette vertices instead"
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
    print("{:<24} {:>7} {:>11} {:>9} {:>7} {:>8}".format(*header))
    for name in args.sequences:
        seq = Path(name)
        if not (seq / "meta.json").is_file():
            print(f"Error: {seq}: not a sequence folder (no meta.json)", file=sys.stderr)
            return 2
        if args.hand:
            rows = hand_offsets(seq, config)
        else:
            rows = offsets(seq, config, grids, normal_reach=args.normal_reach)
        report["sequences"][seq.name] = {str(g): r for g, r in rows.items()}
        for g, r in rows.items():
            print(
                f"{seq.name:<24} {g:>7} {r['median_px']:>11.2f} {r['mean_px']:>9.2f} "
                f"{r['points']:>7} {r['deeper_than_3px']:>8}"
            )
    print(json.dumps(report))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
