"""``--meshes ply|obj``: both the hand meshes and the object points in the format asked for."""

from __future__ import annotations

import types

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from grag_jax.formats import HandObjectState
from grag_jax.hand import default_hand, posed_hand
from grag_jax.tracker import write_meshes


def _result(n=2):
    rng = np.random.default_rng(0)
    state = HandObjectState(
        object_R=Rotation.random(n, random_state=1).as_matrix(),
        object_t=rng.normal(size=(n, 3)),
        object_scale=1.3,
        hand_pose=rng.normal(scale=0.2, size=(n, 45)),
        hand_global_orient=rng.normal(scale=0.3, size=(n, 3)),
        hand_transl=rng.normal(scale=0.1, size=(n, 3)),
        hand_betas=np.zeros(10),
        hand_scale=1.0,
    )
    return types.SimpleNamespace(state=state)


@pytest.mark.parametrize("fmt", ["ply", "obj"])
def test_meshes_are_written_in_the_format_asked_for(fmt, tmp_path):
    result, hand = _result(), default_hand()
    points = np.random.default_rng(2).normal(scale=0.05, size=(50, 3))
    assert write_meshes(tmp_path, result, hand, points, fmt=fmt) == 2
    files = sorted(p.name for p in (tmp_path / "meshes").iterdir())
    assert files == [f"{k}_{i:06d}.{fmt}" for k in ("hand", "object") for i in range(2)]
    s = result.state
    verts, _ = posed_hand(hand, s.hand_betas, s.hand_pose, s.hand_global_orient, s.hand_transl)
    for i in range(2):
        obj = trimesh.load(tmp_path / "meshes" / f"object_{i:06d}.{fmt}", process=False)
        posed = s.object_scale * points @ s.object_R[i].T + s.object_t[i]
        np.testing.assert_allclose(np.asarray(obj.vertices), posed, atol=1e-6)
        mesh = trimesh.load(tmp_path / "meshes" / f"hand_{i:06d}.{fmt}", process=False)
        assert len(mesh.faces) == len(hand.faces)
        np.testing.assert_allclose(np.asarray(mesh.vertices), verts[i], atol=1e-5)
