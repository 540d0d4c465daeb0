"""The tracker: windowed Stage 3 optimisation over whole sequences, batches and devices."""

from ._checkpoint import CheckpointStore, fingerprint
from ._models import (
    SequenceModels,
    load_hand_model,
    load_sequence_models,
    loss_weights,
    object_models,
    objective_config,
)
from ._optimise import (
    WINDOW_STATUSES,
    ScaleBounds,
    learning_rates,
    optimise_window,
    optimise_window_optimistix,
    window_status,
)
from ._output import write_meshes, write_result
from ._solve import WindowTask, solve_tasks, stack_tasks, trace_count, use_cpu_devices
from ._track import MODES, SequenceResult, SequenceTracker, track_sequence, track_sequences

__all__ = [
    "MODES",
    "WINDOW_STATUSES",
    "CheckpointStore",
    "ScaleBounds",
    "SequenceModels",
    "SequenceTracker",
    "SequenceResult",
    "WindowTask",
    "fingerprint",
    "learning_rates",
    "load_hand_model",
    "load_sequence_models",
    "loss_weights",
    "object_models",
    "objective_config",
    "optimise_window",
    "optimise_window_optimistix",
    "solve_tasks",
    "stack_tasks",
    "trace_count",
    "track_sequence",
    "track_sequences",
    "use_cpu_devices",
    "window_status",
    "write_meshes",
    "write_result",
]
