"""result.npz round trip and its error messages."""

from __future__ import annotations

import numpy as np
import pytest

from grag_jax.evaluation import TrackResult, load_result, save_result


def _result(n=3):
    rng = np.random.default_rng(0)
    return TrackResult(
        object_R=np.tile(np.eye(3), (n, 1, 1)),
        object_t=rng.normal(size=(n, 3)),
        object_scale=1.1,
        hand_pose=rng.normal(size=(n, 45)),
        hand_global_orient=rng.normal(size=(n, 3)),
        hand_transl=rng.normal(size=(n, 3)),
        hand_betas=rng.normal(size=10),
        hand_scale=1.0,
        joints3d=rng.normal(size=(n, 21, 3)),
    )


def test_round_trip(tmp_path):
    r = _result()
    path = save_result(tmp_path / "out", r)
    assert path.name == "result.npz"
    back = load_result(tmp_path / "out")
    for key in ("object_R", "object_t", "hand_pose", "joints3d", "hand_betas"):
        np.testing.assert_array_equal(getattr(back, key), getattr(r, key))
    assert back.object_scale == pytest.approx(1.1)


def test_bad_result_names_file_and_field(tmp_path):
    r = _result()
    arrays = {
        k: getattr(r, k)
        for k in (
            "object_R",
            "object_t",
            "object_scale",
            "hand_pose",
            "hand_global_orient",
            "hand_transl",
            "hand_betas",
            "hand_scale",
        )
    }
    np.savez(tmp_path / "result.npz", **arrays)
    with pytest.raises(ValueError, match="missing keys.*joints3d"):
        load_result(tmp_path)
    arrays["joints3d"] = np.zeros((3, 20, 3))
    np.savez(tmp_path / "result.npz", **arrays)
    with pytest.raises(ValueError, match="'joints3d' has shape"):
        load_result(tmp_path / "result.npz")
