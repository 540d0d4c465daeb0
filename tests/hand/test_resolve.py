"""`load_hand_model`: the one resolver of a sequence's ``meta.json: hand_model``."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from grag_jax.hand import default_hand, load_hand_model


def test_procedural_names_give_the_built_in_hand():
    for name in ("procedural", "procedural-v1"):
        model = load_hand_model(name, "left")
        assert model.side == "left"
        np.testing.assert_array_equal(model.faces, default_hand("left").faces)


def test_unknown_names_are_refused_with_the_field_named():
    with pytest.raises(ValueError, match="hand_model"):
        load_hand_model("mano-right", "right")


@pytest.mark.assets
def test_gltf_relative_to_the_sequence_and_side_checked(shared_assets, tmp_path):
    shutil.copy(shared_assets / "hands" / "webxr_generic_hand_right.glb", tmp_path / "hand.glb")
    shutil.copy(shared_assets / "hands" / "webxr_generic_hand_right.glb", tmp_path / "right.glb")
    # "hand.glb" does not say its side: the sequence's is taken.
    model = load_hand_model("hand.glb", "right", root=tmp_path)
    assert model.side == "right" and model.num_vertices > 0
    with pytest.raises(ValueError, match="right glTF hand"):
        load_hand_model("right.glb", "left", root=tmp_path)
    with pytest.raises(FileNotFoundError):
        load_hand_model("hand.glb", "right")  # not in the working directory
