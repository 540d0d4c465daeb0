"""With exact inputs the truth is (nearly) a fixed point of the tracker, and the unbiased depth
term is what makes it so: the paper's literal depth coupling pulls hand and object apart."""

import numpy as np
import pytest

from grag_jax.config import load_config
from grag_jax.evaluation import evaluate_sequence
from grag_jax.synth import SynthConfig, generate_sequence
from grag_jax.tracker import track_sequence


@pytest.fixture(scope="module")
def exact_sequence(tmp_path_factory):
    cfg = SynthConfig(
        object="printed_box", num_frames=9, width=320, height=240, noise="none", seed=0
    )
    return generate_sequence(cfg, tmp_path_factory.mktemp("exact") / "box")


def _drift(seq, overrides):
    config = load_config(overrides=["window.steps=60", *overrides])
    result = track_sequence(seq, None, config, mode="parallel")
    s = evaluate_sequence(result.state, seq, icp_random_starts=0)
    return s["summary"], result


def test_exact_inputs_stay_at_the_truth(exact_sequence):
    summary, result = _drift(exact_sequence, [])
    assert np.all(np.isfinite(result.state.object_t))
    # Measured on this sequence: CD_h 0.21 cm^2, translation 2.7 mm, rotation 0.96 deg, MPJPE
    # 1.1 mm (docs/OBJECTIVE.md has the suite figures and what still pulls).
    assert summary["cd_h_sq_cm2"] < 0.5
    assert summary["trans_err_mm"] < 4.0
    assert summary["rot_err_deg"] < 2.5
    assert summary["mpjpe_mm"] < 2.0
