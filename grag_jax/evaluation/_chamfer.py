"""Chamfer distance and F-score between point sets, with HOLD's conventions.

HOLD (Fan et al., CVPR 2024) scores object shape with the *squared* chamfer distance in cm^2:
the sum of the two mean squared nearest-neighbour distances, after converting metres to cm. Its
ARCTIC evaluation uses the plain (square-root) variant: the sum of the two mean nearest-neighbour
distances in cm. Both are returned, under explicit names, because the literature mixes them.
F-scores use precision = fraction of predicted points within the threshold of the ground truth,
recall = fraction of ground-truth points within the threshold of the prediction, and report the
harmonic mean in percent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ChamferResult", "chamfer_distance", "nearest_distances"]


@dataclass(frozen=True)
class ChamferResult:
    """Chamfer distance and F-scores between a prediction and a ground truth point set.

    Attributes:
        cd_sq_cm2: HOLD's variant: mean squared NN distance pred->gt plus gt->pred, in cm^2.
        cd_cm: plain variant: mean NN distance pred->gt plus gt->pred, in cm.
        f5: F-score at 5 mm, in percent.
        f10: F-score at 10 mm, in percent.
        precision10: percent of predicted points within 10 mm of the ground truth.
        recall10: percent of ground-truth points within 10 mm of the prediction.
    """

    cd_sq_cm2: float
    cd_cm: float
    f5: float
    f10: float
    precision10: float
    recall10: float


def nearest_distances(query: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Euclidean distance from every query point to its nearest reference point."""
    query = np.asarray(query, dtype=np.float64).reshape(-1, 3)
    reference = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
    if len(query) == 0 or len(reference) == 0:
        raise ValueError("nearest_distances: both point sets must be non-empty")
    # Imported here: scipy.spatial takes ~0.4 s to import, and viewing a result does not need it.
    from scipy.spatial import cKDTree

    d, _ = cKDTree(reference).query(query, k=1)
    return d


def _fscore(pred_to_gt: np.ndarray, gt_to_pred: np.ndarray, threshold: float) -> float:
    precision = float(np.mean(pred_to_gt < threshold))
    recall = float(np.mean(gt_to_pred < threshold))
    if precision + recall == 0.0:
        return 0.0
    return 100.0 * 2.0 * precision * recall / (precision + recall)


def chamfer_distance(pred: np.ndarray, gt: np.ndarray) -> ChamferResult:
    """Chamfer distance and F5/F10 between two point sets given in metres.

    Args:
        pred: predicted points [N, 3], metres.
        gt: ground-truth points [M, 3], metres.
    """
    pred_to_gt = nearest_distances(pred, gt)
    gt_to_pred = nearest_distances(gt, pred)
    p_cm = pred_to_gt * 100.0
    g_cm = gt_to_pred * 100.0
    return ChamferResult(
        cd_sq_cm2=float(np.mean(p_cm**2) + np.mean(g_cm**2)),
        cd_cm=float(np.mean(p_cm) + np.mean(g_cm)),
        f5=_fscore(pred_to_gt, gt_to_pred, 0.005),
        f10=_fscore(pred_to_gt, gt_to_pred, 0.010),
        precision10=100.0 * float(np.mean(pred_to_gt < 0.010)),
        recall10=100.0 * float(np.mean(gt_to_pred < 0.010)),
    )
