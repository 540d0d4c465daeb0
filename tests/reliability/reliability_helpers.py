"""Helpers shared by the reliability tests."""


def fake_result(sequence, *, windows: int = 2, steps: int = 3):
    """A `SequenceResult` made from a sequence's initialisation (no tracking needed)."""
    import dataclasses

    import numpy as np

    from grag_jax.formats import open_sequence
    from grag_jax.tracker import SequenceResult

    init = open_sequence(sequence).init()
    n = init.object_t.shape[0]
    state = dataclasses.replace(init, joints3d=np.zeros((n, 21, 3)) + init.hand_transl[:, None])
    return SequenceResult(
        state=state,
        loss_history=np.linspace(2.0, 1.0, windows * steps).reshape(windows, steps),
        window_starts=np.arange(windows) * 7,
        timings={"total_seconds": 1.0, "windows": windows},
    )
