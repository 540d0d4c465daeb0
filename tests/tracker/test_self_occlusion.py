"""The depth residuals without self-occluded points: zero at the truth of a grasp.

In a grasp many of the hand's front-facing vertices inside its mask lie behind other fingers,
and a mug's far inner wall lies behind its near wall; the depth map shows the nearer part
there, so the plain median residual is biased at the truth. ``terms.self_occlusion`` leaves
those points out by geometry (`grag_jax.geometry.occluded_by_nearer`).
"""

import dataclasses

import equinox as eqx
import numpy as np
import pytest
from tracker_helpers import task_args

from grag_jax.config import load_config
from grag_jax.objective import TERM_NAMES, stage3_frame_losses
from grag_jax.synth import SynthConfig, generate_sequence
from grag_jax.tracker import SequenceTracker


@pytest.fixture(scope="module")
def exact_grasp(tmp_path_factory):
    cfg = SynthConfig(
        object="mug",
        num_frames=22,
        width=320,
        height=240,
        camera="orbit",
        occlusion="heavy",
        noise="none",
        seed=103,
    )
    return generate_sequence(cfg, tmp_path_factory.mktemp("occlusion") / "mug")


def _depth_losses(seq, occlusion: bool) -> np.ndarray:
    config = load_config(overrides=[f"terms.self_occlusion={str(occlusion).lower()}"])
    tracker = SequenceTracker(seq, None, config, mode="parallel")
    values = []
    for k in range(tracker.num_windows):
        task = tracker.task(k, from_init=True)  # exact inputs: the initialisation is the truth
        args = task_args(tracker, task, config)
        only_depth = eqx.tree_at(
            lambda w: tuple(getattr(w, t) for t in TERM_NAMES),
            args.weights,
            tuple(getattr(args.weights, t) * (t == "depth") for t in TERM_NAMES),
        )
        losses = stage3_frame_losses(task.y0, dataclasses.replace(args, weights=only_depth))
        values.append(np.asarray(losses)[np.asarray(task.data.valid)])
    return np.concatenate(values)


def test_self_occlusion_removes_the_depth_bias_at_the_truth(exact_grasp):
    plain = _depth_losses(exact_grasp, occlusion=False)
    seen = _depth_losses(exact_grasp, occlusion=True)
    assert np.all(np.isfinite(seen))
    # The plain medians are biased (measured: weighted frame losses up to 0.57, residuals of
    # centimetres); without the hidden points what is left is the exact depth map's pixel
    # rounding (measured: at most 8e-5).
    assert plain.max() > 0.1
    assert seen.max() < 0.1 * plain.max()
