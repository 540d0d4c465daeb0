"""A small synthetic sequence and a "tracked" result of it, shared by the viewer tests."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

NUM_FRAMES = 6
WIDTH, HEIGHT = 128, 96


@pytest.fixture(scope="session")
def small_result(tmp_path_factory) -> tuple[Path, Path]:
    """(sequence folder, result folder): a 6-frame 128x96 synthetic sequence and a result.

    The result is the sequence's initialisation with the hand moved 1 cm and the object turned
    about its vertical axis frame by frame, so it differs visibly from init and ground truth.
    """
    from grag_jax.evaluation import result_from_initialisation, save_result
    from grag_jax.synth import SynthConfig, generate_sequence

    root = tmp_path_factory.mktemp("viewer")
    seq = generate_sequence(
        SynthConfig(num_frames=NUM_FRAMES, width=WIDTH, height=HEIGHT, num_gaussians=1500),
        root / "sequence",
    )
    init = result_from_initialisation(seq)
    angles = np.linspace(0.0, 0.6, NUM_FRAMES)
    turn = np.stack(
        [
            np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
            for a in angles
        ]
    )
    shift = np.array([0.01, 0.0, 0.0])
    result = dataclasses.replace(
        init,
        object_R=init.object_R @ turn,
        hand_transl=init.hand_transl + shift,
        joints3d=init.joints3d + shift,
        hand_vertices=None,
    )
    out = root / "tracked"
    save_result(out, result)
    # A tracker's result also holds its loss history: two windows of three steps.
    with np.load(out / "result.npz") as data:
        arrays = dict(data)
    arrays["loss_history"] = np.array([[3.0, 2.0, 1.0], [6.0, 5.0, 4.0]])
    arrays["window_starts"] = np.array([0, 3])
    np.savez(out / "result.npz", **arrays)
    (out / "result.json").write_text(json.dumps({"sequence": str(seq)}))
    return seq, out
