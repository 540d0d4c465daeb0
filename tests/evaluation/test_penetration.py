"""The evaluator's penetration depth on a synthesised sequence: 0 at the truth, large when the
object is moved into the hand (so its poses, scale and mesh frame are read as the metric says)."""

from __future__ import annotations

import dataclasses

import numpy as np

from grag_jax.evaluation import evaluate_sequence, result_from_initialisation
from grag_jax.synth import SynthConfig, generate_sequence


def test_penetration_is_zero_at_the_truth_and_large_inside(tmp_path):
    cfg = SynthConfig(num_frames=6, width=160, height=120, noise="none", num_gaussians=600)
    seq = generate_sequence(cfg, tmp_path / "seq")
    truth = result_from_initialisation(seq)  # noise "none": the initialisation is the truth
    report = evaluate_sequence(truth, seq, icp_random_starts=0, mdev_min_frames=3)
    np.testing.assert_array_equal(report["per_frame"]["pen_mm"], 0.0)

    # The object's origin (inside the default printed box) moved onto the hand's vertex
    # centroid: much of the hand is then inside the object.
    inside = dataclasses.replace(truth, object_t=truth.hand_vertices.mean(axis=1))
    pen = evaluate_sequence(inside, seq, icp_random_starts=0, mdev_min_frames=3)["per_frame"]
    assert np.all(np.asarray(pen["pen_mm"]) > 5.0), pen["pen_mm"]
