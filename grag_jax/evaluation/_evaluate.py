"""Score a tracking result against a sequence's ground truth; tables and means over sequences.

Which point sets enter which metric (the protocol's choices for this project's data):

- MPJPE: the 21 joints of the result against gt joints3d, wrist-relative, mm.
- CD, F5, F10 (object shape, HOLD): on frame 0, the predicted object points (``object_points``
  of the result, else the sequence's Gaussian asset means) posed by the predicted frame-0 pose
  and scale, against the ground-truth mesh vertices posed by the true pose; similarity ICP
  (1 cm threshold, cube-rotation and random restarts) first, so CD scores shape alone.
- CD_h (HOLD): per frame, the same predicted points minus the predicted wrist against the true
  mesh vertices minus the true wrist (3000 seeded points per side), averaged over frames.
- CDev, MDev, MRRPE, ACC (ARCTIC): the predicted object "vertices" are the ground-truth mesh
  vertices moved by the *predicted* pose and scale, which keeps the vertex correspondence these
  metrics need (so they score pose, not shape). The object root is the mesh's bounding-box
  centre. ACC_o is the topology-agnostic variant GraG uses (root trajectory), ACC_h the
  root-relative hand vertices; both in camera coordinates, at the sequence's fps.
- PenD: per frame the depth of the deepest predicted hand vertex inside the true mesh posed by
  the predicted pose and scale (as for CDev), mm, averaged over frames: contact's physical
  side, which CD_h and CDev do not see.
- Object pose: geodesic rotation error (deg), translation error |t_pred - t_gt| (mm), scale
  error |s_pred / s_gt - 1| (%). ``gt.object_scale`` maps the sequence's asset to the true object
  (an asset at 0.8 x true size has s_gt = 1.25), so this compares the predicted and the true
  *world* size of the object; the true mesh enters every metric at its true size.
- Two hands (`evaluate_hands`): each hand is its view of the sequence scored as above (the
  object's shape ICP once), plus ARCTIC's hand-hand MRRPE between the wrists; combined
  figures are the mean of the hands, the object's once.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..formats import HandObjectState, SequenceReader
from . import _metrics as M
from ._mesh import load_mesh_geometry
from ._result import _open_reader, _require_joints

__all__ = [
    "evaluate_sequence",
    "evaluate_hands",
    "summarise",
    "format_table",
    "TABLE_COLUMNS",
    "TWO_HAND_COLUMNS",
    "OBJECT_METRICS",
    "SHAPE_METRICS",
    "write_report",
]

#: (key, header, format) of the readable table, in display order.
TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("mpjpe_mm", "MPJPE[mm]", "{:.2f}"),
    ("cd_sq_cm2", "CD[cm2]", "{:.3f}"),
    ("cd_cm", "CD[cm]", "{:.3f}"),
    ("f5_pct", "F5[%]", "{:.1f}"),
    ("f10_pct", "F10[%]", "{:.1f}"),
    ("cd_h_sq_cm2", "CDh[cm2]", "{:.2f}"),
    ("cd_h_cm", "CDh[cm]", "{:.2f}"),
    ("cdev_mm", "CDev[mm]", "{:.2f}"),
    ("mdev_mm", "MDev[mm]", "{:.2f}"),
    ("pen_mm", "PenD[mm]", "{:.2f}"),
    ("acc_h_ms2", "ACCh[m/s2]", "{:.2f}"),
    ("acc_o_ms2", "ACCo[m/s2]", "{:.2f}"),
    ("mrrpe_ho_mm", "MRRPE[mm]", "{:.1f}"),
    ("rot_err_deg", "Rot[deg]", "{:.2f}"),
    ("trans_err_mm", "Trans[mm]", "{:.1f}"),
    ("scale_err_pct", "Scale[%]", "{:.1f}"),
    ("success", "Success", "{:.0f}"),
)

#: The table of two-hand sequences: `TABLE_COLUMNS` and the hand-hand MRRPE.
TWO_HAND_COLUMNS: tuple[tuple[str, str, str], ...] = TABLE_COLUMNS + (
    ("mrrpe_hands_mm", "MRRPE-LR[mm]", "{:.1f}"),
)

#: The object shape scores after ICP on frame 0 (HOLD's CD and F-scores).
SHAPE_METRICS = ("cd_sq_cm2", "cd_cm", "f5_pct", "f10_pct")

#: Summary metrics of the object alone: a two-hand result scores them once (both hands share
#: the object); every other metric of `TABLE_COLUMNS` belongs to one hand.
OBJECT_METRICS = frozenset(
    {
        *SHAPE_METRICS,
        "acc_o_ms2",
        "rot_err_deg",
        "trans_err_mm",
        "scale_err_pct",
    }
)


def _nanmean(x) -> float:
    x = np.asarray(x, dtype=np.float64)
    return float(np.nanmean(x)) if x.size and np.any(np.isfinite(x)) else float("nan")


def _to_camera(R_wc, t_wc, X):
    return np.einsum("tij,t...j->t...i", R_wc, X) + t_wc.reshape(
        (len(t_wc),) + (1,) * (X.ndim - 2) + (3,)
    )


def evaluate_sequence(
    result: HandObjectState,
    sequence: str | Path | SequenceReader,
    *,
    icp_random_starts: int = 8,
    mdev_min_frames: int = 15,
    seed: int = 0,
    object_shape: Mapping[str, float] | None = None,
) -> dict:
    """All metrics of ``result`` on ``sequence`` (which must hold ground truth).

    ``result`` is a result as the tracker returns it (``.state``) or `load_result` reads it.
    ``sequence`` is a folder or a reader; the hand scored is the reader's (``meta.hand_side``;
    a two-hand folder's other hand through `grag_jax.formats.SequenceReader.hand_view`).
    ``object_shape``: the frame-0 shape scores (`SHAPE_METRICS`) of an earlier report of the
    same predicted object, reused instead of running the ICP again (the hands of a two-hand
    result share the object). Returns a dict with ``summary`` (scalars, units in the names) and
    ``per_frame`` (lists).
    """
    _require_joints(result, "evaluate_sequence")
    from ..formats import read_gaussian_ply
    from ..hand import load_hand_model, posed_hand

    reader = _open_reader(sequence)
    gt = reader.ground_truth()
    if gt is None or gt.joints3d is None:
        raise ValueError(f"{reader.root}: no ground truth (gt/gt.npz with joints3d) to score")
    n = reader.num_frames
    if result.num_frames != n:
        raise ValueError(f"result has {result.num_frames} frames, {reader.root} has {n}")
    if reader.gt_mesh_path is None:
        raise ValueError(f"{reader.root}: meta.json names no gt_object_mesh")
    x_gt, gt_faces = load_mesh_geometry(reader.gt_mesh_path)
    pred_local = result.object_points
    if pred_local is None:
        pred_local = np.asarray(read_gaussian_ply(reader.gaussians_path).means, np.float64)

    def pose(R, t, s, x):
        return s * np.einsum("tij,pj->tpi", R, x) + t[:, None]

    # The true mesh is in metres in the asset's frame up to the asset's size error:
    # x_mesh = gt.object_scale * x_asset (docs/FORMAT.md). In asset coordinates it is posed by
    # any (R, t, s) like the asset itself, so the truth poses it at true size and a prediction
    # at the size its scale implies.
    x_gt_asset = x_gt / gt.object_scale
    gt_obj = pose(gt.object_R, gt.object_t, gt.object_scale, x_gt_asset)
    pr_obj_corr = pose(result.object_R, result.object_t, result.object_scale, x_gt_asset)
    pr_pts = pose(result.object_R[:1], result.object_t[:1], result.object_scale, pred_local)

    summary: dict[str, float] = {}
    per_frame: dict[str, list] = {}

    mp = M.mpjpe_mm(result.joints3d, gt.joints3d)
    summary["mpjpe_mm"] = _nanmean(mp)
    per_frame["mpjpe_mm"] = mp.tolist()

    if object_shape is None:
        cd = M.object_chamfer_after_icp(
            pr_pts[0], gt_obj[0], seed=seed, num_random_starts=icp_random_starts
        )
        object_shape = dict(cd_sq_cm2=cd.cd_sq_cm2, cd_cm=cd.cd_cm, f5_pct=cd.f5, f10_pct=cd.f10)
    summary.update({key: float(object_shape[key]) for key in SHAPE_METRICS})

    rng = np.random.default_rng(seed)
    sub = rng.permutation(len(pred_local))[:3000]
    pr_all = pose(result.object_R, result.object_t, result.object_scale, pred_local[sub])
    cdh = M.hand_relative_chamfer(pr_all, result.joints3d[:, 0], gt_obj, gt.joints3d[:, 0])
    cdh_sq = np.array([c.cd_sq_cm2 for c in cdh])
    cdh_cm = np.array([c.cd_cm for c in cdh])
    summary["cd_h_sq_cm2"] = _nanmean(cdh_sq)
    summary["cd_h_cm"] = _nanmean(cdh_cm)
    per_frame["cd_h_sq_cm2"] = cdh_sq.tolist()

    # Object roots: bounding-box centre of the true mesh, moved by each pose.
    root_local = 0.5 * (x_gt_asset.min(0) + x_gt_asset.max(0))
    gt_root = pose(gt.object_R, gt.object_t, gt.object_scale, root_local[None])[:, 0]
    pr_root = pose(result.object_R, result.object_t, result.object_scale, root_local[None])[:, 0]
    mr = M.mrrpe_mm(result.joints3d[:, 0], pr_root, gt.joints3d[:, 0], gt_root)
    summary["mrrpe_ho_mm"] = _nanmean(mr)
    per_frame["mrrpe_ho_mm"] = mr.tolist()

    R_wc, t_wc = reader.R_wc, reader.t_wc
    fps = float(reader.meta.fps)
    acc_o = M.acceleration_error_ms2(
        _to_camera(R_wc, t_wc, pr_root[:, None]), _to_camera(R_wc, t_wc, gt_root[:, None]), fps
    )
    summary["acc_o_ms2"] = _nanmean(acc_o)

    gt_hv = reader.gt_hand_vertices()
    pr_hv = result.hand_vertices
    if pr_hv is None:
        # Hand vertices from the parameters, with the model the sequence names.
        model = load_hand_model(reader.meta.hand_model, reader.meta.hand_side, root=reader.root)
        v, _ = posed_hand(model, result.hand_betas, result.hand_pose, result.hand_global_orient)
        pr_hv = result.hand_scale * v + result.hand_transl[:, None]
    if gt_hv is not None and pr_hv is not None and pr_hv.shape == gt_hv.shape:
        gt_hv = np.asarray(gt_hv, np.float64)
        gt_rel = _to_camera(R_wc, t_wc, gt_hv) - _to_camera(R_wc, t_wc, gt.joints3d[:, :1])
        pr_rel = _to_camera(R_wc, t_wc, pr_hv) - _to_camera(R_wc, t_wc, result.joints3d[:, :1])
        acc_h = M.acceleration_error_ms2(pr_rel, gt_rel, fps)
        _, idx, contact = M.gt_hand_object_contacts(gt_hv, gt_obj)
        cdev = M.contact_deviation_mm(pr_hv, pr_obj_corr, idx, contact)
        mdev = M.motion_deviation_mm(
            pr_hv, pr_obj_corr, idx, contact, x_gt, min_frames=mdev_min_frames
        )
        summary["acc_h_ms2"] = _nanmean(acc_h)
        summary["cdev_mm"] = _nanmean(cdev)
        summary["mdev_mm"] = _nanmean(mdev)
        per_frame["cdev_mm"] = cdev.tolist()
    else:
        summary.update(acc_h_ms2=math.nan, cdev_mm=math.nan, mdev_mm=math.nan)
    if pr_hv is not None:
        from ..synth import MeshSDF

        pen = M.penetration_depth_mm(
            pr_hv,
            result.object_R,
            result.object_t,
            result.object_scale,
            MeshSDF(x_gt_asset, gt_faces),
        )
        summary["pen_mm"] = _nanmean(pen)
        per_frame["pen_mm"] = pen.tolist()
    else:
        summary["pen_mm"] = math.nan

    rot = M.rotation_error_deg(result.object_R, gt.object_R)
    tr = M.translation_error_mm(result.object_t, gt.object_t)
    summary["rot_err_deg"] = _nanmean(rot)
    summary["trans_err_mm"] = _nanmean(tr)
    summary["scale_err_pct"] = M.scale_error_pct(result.object_scale, gt.object_scale)
    per_frame["rot_err_deg"] = rot.tolist()
    per_frame["trans_err_mm"] = tr.tolist()
    summary["success"] = float(M.is_success(cdh_sq))
    return {
        "sequence": str(reader.root),
        "num_frames": n,
        "summary": summary,
        "per_frame": per_frame,
    }


def _same_object(results: Mapping[str, HandObjectState]) -> None:
    """Refuse hand results that disagree on the object (a two-hand result has one object)."""
    first, *others = results.values()
    for other in others:
        for key in ("object_R", "object_t", "object_scale", "object_points"):
            a, b = getattr(first, key), getattr(other, key)
            if (a is None) != (b is None) or (a is not None and not np.array_equal(a, b)):
                raise ValueError(f"the hands' results disagree on the object's {key!r}")


def evaluate_hands(
    results: Mapping[str, HandObjectState], sequence: str | Path | SequenceReader, **options
) -> dict:
    """ARCTIC's bimanual metrics of a two-hand result on a two-hand sequence.

    ``results`` holds one state per hand of the sequence (`load_hand_results`,
    `results_from_initialisation`), sharing the object. Each hand is scored by
    `evaluate_sequence` on that hand's view of the sequence (its ground truth, vertices and
    hand model), so every single-hand metric exists per hand; the object's shape is matched
    (ICP) once. Added: the hand-hand MRRPE, |(r_left - r_right)_pred - (r_left - r_right)_gt|
    with r the wrists, in mm, averaged over frames. ``options`` are `evaluate_sequence`'s.

    Returns ``per_hand`` (each hand's summary), ``combined`` (the mean of the two hands for
    a hand's metrics, ignoring a hand whose value is NaN; the object's metrics once;
    ``success`` when both hands succeed; ``mrrpe_hands_mm``), ``summary`` (the same dict as
    ``combined``, so means over sequences treat both kinds of report alike),
    ``mrrpe_hands_mm`` and ``per_frame`` (each hand's per-frame lists, and the hand-hand
    MRRPE's).
    """
    reader = _open_reader(sequence)
    sides = tuple(reader.hands)
    if len(sides) != 2:
        raise ValueError(
            f"{reader.root}: a single-hand sequence (hands {list(sides)}): "
            "score it with evaluate_sequence"
        )
    if sorted(results) != sorted(sides):
        raise ValueError(f"results of hands {sorted(results)}, {reader.root} has {list(sides)}")
    _same_object(results)
    per_hand: dict[str, dict] = {}
    per_frame: dict[str, object] = {}
    for side in sides:
        shape = per_hand[sides[0]] if per_hand else None
        report = evaluate_sequence(
            results[side], reader.hand_view(side), object_shape=shape, **options
        )
        per_hand[side], per_frame[side] = report["summary"], report["per_frame"]
    left, right = sides
    gt = {side: reader.hand_view(side).ground_truth() for side in sides}
    # ARCTIC's left-to-right MRRPE is mrrpe_mm with the right wrist as the "hand" root and
    # the left wrist as the other root.
    hands_mr = M.mrrpe_mm(
        results[right].joints3d[:, 0],
        results[left].joints3d[:, 0],
        gt[right].joints3d[:, 0],
        gt[left].joints3d[:, 0],
    )
    combined: dict[str, float] = {}
    for key in per_hand[left]:
        values = [per_hand[side][key] for side in sides]
        if key in OBJECT_METRICS:
            combined[key] = values[0]
        elif key == "success":
            combined[key] = float(min(values))
        else:
            combined[key] = _nanmean(values)
    combined["mrrpe_hands_mm"] = _nanmean(hands_mr)
    per_frame["mrrpe_hands_mm"] = hands_mr.tolist()
    return {
        "sequence": str(reader.root),
        "num_frames": reader.num_frames,
        "hands": list(sides),
        "summary": combined,
        "combined": combined,
        "per_hand": per_hand,
        "mrrpe_hands_mm": combined["mrrpe_hands_mm"],
        "per_frame": per_frame,
    }


def _columns(reports: list[dict]) -> tuple[tuple[str, str, str], ...]:
    """The table's columns: with the hand-hand MRRPE when a report is of two hands."""
    two = any("mrrpe_hands_mm" in r["summary"] for r in reports)
    return TWO_HAND_COLUMNS if two else TABLE_COLUMNS


def summarise(reports: list[dict]) -> dict:
    """Mean of every summary metric over the *successful* sequences, plus the success rate (%).

    As in HOLD and GraG, failed sequences count only in the success rate.
    """
    ok = [r for r in reports if r["summary"].get("success", 0.0) > 0]
    keys = [k for k, _, _ in _columns(reports) if k != "success"]
    mean = {k: _nanmean([r["summary"].get(k, math.nan) for r in ok]) for k in keys}
    mean["success_rate_pct"] = 100.0 * len(ok) / max(len(reports), 1)
    mean["num_sequences"] = len(reports)
    return mean


def format_table(rows: dict[str, dict], *, columns=TABLE_COLUMNS) -> str:
    """A plain-text table: one row per name, one column per metric (units in the header)."""
    names = list(rows)
    width = max([len("sequence")] + [len(n) for n in names])
    cols = "  ".join(h.rjust(max(len(h), 7)) for _, h, _ in columns)
    head = "sequence".ljust(width) + "  " + cols
    lines = [head, "-" * len(head)]
    for name in names:
        cells = []
        for key, h, fmt in columns:
            v = rows[name].get(key, math.nan)
            if key == "success" and "success_rate_pct" in rows[name]:
                v, fmt = rows[name]["success_rate_pct"], "{:.0f}%"
            s = "nan" if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v)
            cells.append(s.rjust(max(len(h), 7)))
        lines.append(name.ljust(width) + "  " + "  ".join(cells))
    return "\n".join(lines)


def write_report(
    path: str | Path | None,
    reports: list[dict],
    names: list[str],
    *,
    errors: dict[str, str] | None = None,
) -> str:
    """Write all reports and their mean as JSON to ``path`` (atomically; metrics that could
    not be computed are ``null``); return the readable table. ``errors``: sequences that could
    not be scored, by name, with the reason (listed in the JSON, not in the mean). With
    ``path`` None nothing is written."""
    from ..formats import write_json

    rows: dict[str, dict] = {}
    for name, report in zip(names, reports, strict=True):
        # A two-hand report: a row per hand, then the combined row.
        for side, summary in report.get("per_hand", {}).items():
            rows[f"{name} [{side}]"] = summary
        rows[f"{name} [combined]" if "per_hand" in report else name] = report["summary"]
    if len(reports) > 1:
        rows["mean (successful)"] = summarise(reports)
    table = format_table(rows, columns=_columns(reports))
    data = {
        "sequences": dict(zip(names, reports, strict=True)),
        "mean": summarise(reports),
        "table": table,
        "errors": dict(errors or {}),
    }
    if path is None:
        return table
    # Valid JSON: a metric that could not be computed is null, never NaN.
    write_json(path, data)
    return table
