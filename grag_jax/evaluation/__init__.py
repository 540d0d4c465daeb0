"""Evaluation with the HOLD and ARCTIC protocols: MPJPE, CD/F-scores after ICP, CD_h, success,
CDev, MDev, ACC, MRRPE, penetration depth, and object pose errors. See docs/EVALUATION.md."""

from ._chamfer import ChamferResult, chamfer_distance, nearest_distances
from ._evaluate import TABLE_COLUMNS, evaluate_sequence, format_table, summarise, write_report
from ._icp import SimilarityAlignment, cube_rotations, icp_similarity, umeyama
from ._metrics import (
    CDH_FAILURE_THRESHOLD,
    acceleration_error_ms2,
    contact_deviation_mm,
    gt_hand_object_contacts,
    hand_relative_chamfer,
    is_success,
    motion_deviation_mm,
    mpjpe_mm,
    mrrpe_mm,
    object_chamfer_after_icp,
    penetration_depth_mm,
    rotation_error_deg,
    scale_error_pct,
    translation_error_mm,
)
from ._result import RESULT_KEYS, load_result, result_from_initialisation, save_result

__all__ = [
    "CDH_FAILURE_THRESHOLD",
    "RESULT_KEYS",
    "TABLE_COLUMNS",
    "ChamferResult",
    "SimilarityAlignment",
    "acceleration_error_ms2",
    "chamfer_distance",
    "contact_deviation_mm",
    "cube_rotations",
    "evaluate_sequence",
    "format_table",
    "gt_hand_object_contacts",
    "hand_relative_chamfer",
    "icp_similarity",
    "is_success",
    "load_result",
    "motion_deviation_mm",
    "mpjpe_mm",
    "mrrpe_mm",
    "nearest_distances",
    "object_chamfer_after_icp",
    "penetration_depth_mm",
    "result_from_initialisation",
    "rotation_error_deg",
    "save_result",
    "scale_error_pct",
    "summarise",
    "translation_error_mm",
    "umeyama",
    "write_report",
]
