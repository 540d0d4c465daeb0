"""Shared helpers of the tracker tests."""

from grag_jax.objective import ObjectiveArgs
from grag_jax.tracker import loss_weights, objective_config


def task_args(tracker, task, config) -> ObjectiveArgs:
    """The objective's arguments for one window task of ``tracker`` under ``config``."""
    return ObjectiveArgs(
        data=task.data,
        object_sog=task.object_sog,
        object_shape=task.object_shape,
        hand=tracker.models.hand,
        hand_betas=task.hand_betas,
        weights=loss_weights(config),
        config=objective_config(config),
    )
