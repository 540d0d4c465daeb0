"""Every hand model kind evaluates end to end: synthesise with it, score, no NaN.

The sequence names its model in ``meta.json: hand_model``; evaluation resolves it with the same
function as the tracker and the viewer (`grag_jax.hand.load_hand_model`), so MANO and glTF
sequences give every metric, hand-object ones (CDev, MDev, ACC_h) included.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from grag_jax.evaluation import evaluate_sequence, result_from_initialisation
from grag_jax.formats import open_sequence
from grag_jax.hand import default_hand
from grag_jax.synth import SynthConfig, generate_sequence


@pytest.fixture(params=["procedural", "mano", "gltf"])
def hand_model(request, tmp_path_factory):
    if request.param == "procedural":
        return "procedural"
    if request.param == "mano":
        write = request.getfixturevalue("write_mano_pkl")
        return str(write(tmp_path_factory.mktemp("mano") / "MANO_RIGHT.pkl", default_hand()))
    assets = request.getfixturevalue("shared_assets")
    return str(assets / "hands" / "webxr_generic_hand_right.glb")


def test_each_hand_model_kind_evaluates_with_every_metric(hand_model, tmp_path):
    cfg = SynthConfig(
        num_frames=8, width=160, height=120, noise="light", num_gaussians=800, hand_model=hand_model
    )
    seq = generate_sequence(cfg, tmp_path / "seq")
    reader = open_sequence(seq)
    assert reader.meta.hand_model == hand_model
    init = result_from_initialisation(seq)
    assert init.hand_vertices.shape == reader.gt_hand_vertices().shape
    # Without vertices in the result, evaluation poses the hand with the sequence's model.
    for result in (init, dataclasses.replace(init, hand_vertices=None)):
        summary = evaluate_sequence(result, seq, icp_random_starts=1, mdev_min_frames=3)["summary"]
        bad = {k: v for k, v in summary.items() if not math.isfinite(v)}
        assert not bad, f"{hand_model}: metrics not finite: {bad}"
