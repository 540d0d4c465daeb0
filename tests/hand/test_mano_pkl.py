"""Loading MANO pkl files in the official structure (chumpy objects, sparse regressor)."""

from __future__ import annotations

import pickle
import sys
import types

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse

from grag_jax.hand import (
    MANO_FINGERTIP_IDS,
    MANOFormatError,
    default_hand,
    hand_forward,
    load_mano_pkl,
    mirror_pose,
)


def _write_official_structure(path, arrays: dict) -> None:
    """Pickle like the official file: chumpy ``Ch`` objects and a scipy sparse regressor.

    A stand-in ``chumpy.ch.Ch`` exists in ``sys.modules`` only while writing.
    """
    chumpy = types.ModuleType("chumpy")
    ch_mod = types.ModuleType("chumpy.ch")

    class Ch:
        def __init__(self, x):
            self.x = np.asarray(x)
            self._dirty_vars = set()
            self._itr = None

    Ch.__module__ = "chumpy.ch"
    Ch.__qualname__ = "Ch"
    ch_mod.Ch = Ch
    chumpy.ch = ch_mod
    sys.modules["chumpy"], sys.modules["chumpy.ch"] = chumpy, ch_mod
    try:
        data = {
            "v_template": Ch(arrays["v_template"]),
            "shapedirs": Ch(arrays["shapedirs"]),
            "posedirs": arrays["posedirs"],
            "J_regressor": scipy.sparse.csc_matrix(arrays["J_regressor"]),
            "weights": Ch(arrays["weights"]),
            "kintree_table": np.array([[4294967295] + list(range(15)), list(range(16))]),
            "hands_components": arrays["hands_components"],
            "hands_mean": arrays["hands_mean"],
            "hands_coeffs": np.zeros((4, 45)),
            "f": arrays["f"].astype(np.uint32),
            "J": arrays["J_regressor"] @ arrays["v_template"],
            "bs_style": "lbs",
            "bs_type": "lrotmin",
        }
        data["kintree_table"][0, 1:] = [0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14]
        with open(path, "wb") as fh:
            pickle.dump(data, fh, protocol=2)
    finally:
        del sys.modules["chumpy"], sys.modules["chumpy.ch"]


def _arrays_from(model, rng):
    return {
        "v_template": np.asarray(model.v_template),
        "shapedirs": np.asarray(model.shapedirs),
        "posedirs": rng.normal(scale=1e-3, size=np.shape(model.posedirs)),
        "J_regressor": np.asarray(model.j_regressor),
        "weights": np.asarray(model.weights),
        "hands_components": np.linalg.qr(rng.normal(size=(45, 45)))[0],
        "hands_mean": rng.normal(scale=0.1, size=45),
        "f": model.faces,
    }


def test_official_structure_loads_without_chumpy(tmp_path):
    assert "chumpy" not in sys.modules
    rng = np.random.default_rng(0)
    arrays = _arrays_from(default_hand(), rng)
    path = tmp_path / "MANO_RIGHT.pkl"
    _write_official_structure(path, arrays)
    model = load_mano_pkl(path)
    assert "chumpy" not in sys.modules
    assert model.side == "right"
    for key, field in [("v_template", model.v_template), ("shapedirs", model.shapedirs),
                       ("posedirs", model.posedirs), ("J_regressor", model.j_regressor),
                       ("hands_mean", model.hands_mean)]:  # fmt: skip
        np.testing.assert_allclose(field, arrays[key], atol=1e-12)
    np.testing.assert_array_equal(model.faces, arrays["f"])
    # Pose blend shapes take part in the forward pass.
    pose = jnp.asarray(rng.normal(scale=0.3, size=45))
    a = hand_forward(model, jnp.zeros(10), pose, jnp.zeros(3), jnp.zeros(3))
    b = hand_forward(default_hand(), jnp.zeros(10), pose, jnp.zeros(3), jnp.zeros(3))
    assert 1e-5 < float(jnp.abs(a.vertices - b.vertices).max()) < 0.05


def test_mano_topology_gets_mano_fingertips_and_side_from_name(tmp_path):
    rng = np.random.default_rng(1)
    n = 778
    hand = default_hand()
    # A 778-vertex stand-in: the procedural hand's vertices plus two duplicates.
    idx = np.concatenate([np.arange(hand.num_vertices), [0, 1]])
    arrays = _arrays_from(hand, rng)
    for key in ("v_template", "shapedirs", "posedirs", "weights"):
        arrays[key] = arrays[key][idx]
    arrays["J_regressor"] = np.concatenate([arrays["J_regressor"], np.zeros((16, 2))], 1)
    assert arrays["v_template"].shape[0] == n
    path = tmp_path / "MANO_LEFT.pkl"
    _write_official_structure(path, arrays)
    left = load_mano_pkl(path)
    assert left.side == "left" and left.fingertip_ids == MANO_FINGERTIP_IDS
    right = load_mano_pkl(path, side="right")  # mirrored
    assert right.side == "right"
    pose = jnp.asarray(rng.normal(scale=0.3, size=45))
    out_l = hand_forward(left, jnp.zeros(10), pose, jnp.zeros(3), jnp.zeros(3))
    out_r = hand_forward(right, jnp.zeros(10), mirror_pose(pose), jnp.zeros(3), jnp.zeros(3))
    np.testing.assert_allclose(out_r.vertices, out_l.vertices * jnp.array([-1, 1, 1]), atol=1e-9)


def test_files_that_are_not_hand_models_get_clear_errors(tmp_path):
    not_a_model = tmp_path / "MANO_RIGHT.pkl"
    with open(not_a_model, "wb") as fh:
        pickle.dump({"vertices": np.zeros((3, 3))}, fh)
    with pytest.raises(MANOFormatError, match=r"MANO_RIGHT\.pkl.*missing field.*v_template"):
        load_mano_pkl(not_a_model)
    text = tmp_path / "notes.pkl"
    text.write_text("hello")
    with pytest.raises(MANOFormatError, match="notes.pkl"):
        load_mano_pkl(text)

    class Evil:
        def __reduce__(self):
            return (print, ("side effect",))

    evil = tmp_path / "evil.pkl"
    evil.write_bytes(pickle.dumps({"v_template": Evil()}))
    with pytest.raises(MANOFormatError, match="refusing"):
        load_mano_pkl(evil)
    rng = np.random.default_rng(2)
    arrays = _arrays_from(default_hand(), rng)
    arrays["weights"] = arrays["weights"][:, :15]
    bad = tmp_path / "bad.pkl"
    _write_official_structure(bad, arrays)
    with pytest.raises(MANOFormatError, match="'weights'.*expected"):
        load_mano_pkl(bad)
