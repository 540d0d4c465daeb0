"""The tracker: windowed Stage 3 optimisation over whole sequences, batches and devices."""

from ._candidates import (
    NUM_POSE_CANDIDATES,
    agreeing_estimate,
    choose_pose_candidates,
    consensus_frame,
    principal_flips,
    temporal_outliers,
)
from ._checkpoint import (
    CheckpointError,
    CheckpointMismatchError,
    CheckpointStore,
    fingerprint,
    input_digests,
)
from ._lock import OutputLock, OutputLockedError
from ._models import (
    SequenceModels,
    load_sequence_models,
    loss_weights,
    object_models,
    objective_config,
    quadtree_options,
)
from ._optimise import (
    WINDOW_STATUSES,
    ScaleBounds,
    learning_rates,
    optimise_window,
    optimise_window_optimistix,
    parallel_hand_factors,
    parallel_object_factors,
    sequential_object_factors,
    window_status,
)
from ._output import (
    NonFiniteResultError,
    check_finite_result,
    publish_outputs,
    write_meshes,
    write_result,
)
from ._overlay import draw_tracking, overlay_montage, plot_errors
from ._solve import WindowTask, frame_split, solve_layout, solve_tasks, stack_tasks
from ._track import (
    MODES,
    SequenceResult,
    SequenceTracker,
    WindowDivergedError,
    track_sequence,
    track_sequences,
)
from ._unseen import hand_seen, hold_unseen_hands, seen_neighbours

__all__ = [
    "MODES",
    "NUM_POSE_CANDIDATES",
    "WINDOW_STATUSES",
    "CheckpointError",
    "CheckpointMismatchError",
    "CheckpointStore",
    "NonFiniteResultError",
    "OutputLock",
    "OutputLockedError",
    "ScaleBounds",
    "SequenceModels",
    "SequenceTracker",
    "SequenceResult",
    "WindowDivergedError",
    "WindowTask",
    "agreeing_estimate",
    "check_finite_result",
    "choose_pose_candidates",
    "consensus_frame",
    "draw_tracking",
    "fingerprint",
    "frame_split",
    "hand_seen",
    "hold_unseen_hands",
    "input_digests",
    "learning_rates",
    "load_sequence_models",
    "loss_weights",
    "object_models",
    "objective_config",
    "quadtree_options",
    "optimise_window",
    "optimise_window_optimistix",
    "parallel_hand_factors",
    "parallel_object_factors",
    "seen_neighbours",
    "sequential_object_factors",
    "principal_flips",
    "temporal_outliers",
    "overlay_montage",
    "plot_errors",
    "publish_outputs",
    "solve_layout",
    "solve_tasks",
    "stack_tasks",
    "track_sequence",
    "track_sequences",
    "window_status",
    "write_meshes",
    "write_result",
]
