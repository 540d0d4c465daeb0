"""result.npz round trip and its error messages."""

from __future__ import annotations

import numpy as np
import pytest

from grag_jax.evaluation import load_result, save_result
from grag_jax.formats import HandObjectState


def _result(n=3):
    rng = np.random.default_rng(0)
    return HandObjectState(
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
    assert back.object_points is None and back.hand_vertices is None


def test_round_trip_keeps_the_optional_shape_fields(tmp_path):
    import dataclasses

    rng = np.random.default_rng(1)
    r = dataclasses.replace(
        _result(), object_points=rng.normal(size=(7, 3)), hand_vertices=rng.normal(size=(3, 5, 3))
    )
    back = load_result(save_result(tmp_path / "r.npz", r))
    np.testing.assert_array_equal(back.object_points, r.object_points)
    np.testing.assert_array_equal(back.hand_vertices, r.hand_vertices)
    assert back.slice(1, 3).hand_vertices.shape == (2, 5, 3)


def test_a_state_without_joints_is_not_a_result(tmp_path):
    import dataclasses

    from grag_jax.evaluation import evaluate_sequence

    r = dataclasses.replace(_result(), joints3d=None)
    with pytest.raises(ValueError, match="save_result: the result has no joints3d"):
        save_result(tmp_path, r)
    with pytest.raises(ValueError, match="evaluate_sequence: the result has no joints3d"):
        evaluate_sequence(r, tmp_path)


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
