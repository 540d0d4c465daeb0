"""``loss_history``'s shape as docs/OUTPUT.md gives it: (W, window.steps) for AdamW, (W, 2) for
an optimistix solver (before and after)."""

import numpy as np
import pytest

from grag_jax.config import load_config
from grag_jax.formats import write_example_sequence
from grag_jax.tracker import track_sequence

SMALL = [
    "sog.num_object_gaussians=64",
    "sog.max_image_gaussians=64",
    "sog.num_neighbours=8",
    "optimizer.max_steps_optimistix=3",
]


@pytest.mark.slow  # the BFGS program compiles for a minute on 2 cores
def test_an_optimistix_solver_records_the_loss_before_and_after(tmp_path):
    seq = write_example_sequence(tmp_path / "s", num_frames=9, width=64, height=48, seed=0)
    config = load_config(overrides=SMALL + ["optimizer.solver=bfgs", "window.steps=5"])
    result = track_sequence(seq, tmp_path / "out", config)
    assert result.loss_history.shape == (2, 2)  # windows at 0 and 7; before, after
    assert np.all(np.isfinite(result.loss_history))
