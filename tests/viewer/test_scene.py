"""The viewers' shared scene: layers, per-frame numbers, splat geometry and input checks."""

from __future__ import annotations

import numpy as np
import pytest

from grag_jax.viewer import (
    ViewerInputError,
    load_scene,
    matrix_to_quat_wxyz,
    most_opaque,
    quat_wxyz_to_matrix,
    resolve_sequence,
)


@pytest.fixture(scope="module")
def scene(small_result):
    seq, res = small_result
    return load_scene([res], seq)


def test_layers_and_numbers(scene, small_result):
    from grag_jax.formats import open_sequence

    kinds = [la.kind for la in scene.layers]
    assert kinds == ["result", "init", "gt"]
    n = scene.num_frames
    reader = open_sequence(small_result[0])
    init = reader.init()
    tracked, init_layer, gt = scene.layers
    for la in scene.layers:
        assert la.hand_vertices.shape == (n, len(np.unique(scene.hand_faces)), 3)
        assert la.joints.shape == (n, 21, 3)
    # The result was posed from its parameters: 1 cm from the initialisation's hand.
    moved = tracked.hand_vertices - init_layer.hand_vertices
    np.testing.assert_allclose(moved, np.broadcast_to([0.01, 0, 0], moved.shape), atol=1e-5)
    np.testing.assert_allclose(init_layer.object_t, init.object_t)
    # Window loss: the last value of the last window covering each frame.
    np.testing.assert_allclose(tracked.metrics["window_loss"], [1, 1, 1, 4, 4, 4])
    # Errors against the ground truth, per frame; the result turned the object further.
    for key in ("rot_err_deg", "trans_err_mm", "mpjpe_mm", "cd_h_sq_cm2"):
        assert tracked.metrics[key].shape == (n,) and np.all(np.isfinite(tracked.metrics[key]))
    turn = np.degrees(np.linspace(0, 0.6, n))
    assert tracked.metrics["rot_err_deg"][-1] > init_layer.metrics["rot_err_deg"][-1]
    assert abs(tracked.metrics["rot_err_deg"][0] - init_layer.metrics["rot_err_deg"][0]) < 1e-6
    assert turn[-1] > 30
    assert not gt.metrics


def test_sequence_from_result_json(small_result):
    seq, res = small_result
    assert resolve_sequence([res], None) == seq


def test_bad_inputs_name_the_file(small_result, tmp_path):
    seq, res = small_result
    with pytest.raises(ViewerInputError, match="no tracking result"):
        load_scene([tmp_path / "nothing"], seq)
    with np.load(res / "result.npz") as data:
        arrays = {k: data[k][:3] if data[k].ndim and k != "hand_betas" else data[k] for k in data}
    arrays["loss_history"] = arrays["loss_history"][:1]
    arrays["window_starts"] = arrays["window_starts"][:1]
    short = tmp_path / "short"
    short.mkdir()
    np.savez(short / "result.npz", **arrays)
    with pytest.raises(ViewerInputError, match=r"short/result.npz.*3 frames, expected 6"):
        load_scene([short], seq)
    with pytest.raises(ViewerInputError, match="--seq"):
        load_scene([short])


def test_splat_mesh_colours_and_pose(scene):
    from grag_jax.synth import RenderMesh, render_scene

    s = scene.splats
    R = quat_wxyz_to_matrix(np.array([0.9, 0.1, -0.3, 0.2]))
    np.testing.assert_allclose(quat_wxyz_to_matrix(matrix_to_quat_wxyz(R)), R, atol=1e-12)
    t = np.array([0.0, 0.0, 0.4])
    verts, faces, uv, texture = s.mesh(1.0, R, t)
    assert verts.shape == (6 * s.num_splats, 3) and faces.shape == (8 * s.num_splats, 3)
    # Every splat is centred on its posed mean and coloured with its own texel.
    np.testing.assert_allclose(verts.reshape(-1, 6, 3).mean(1), s.centers @ R.T + t, atol=1e-12)
    k = s.num_splats // 2
    v, f = slice(6 * k, 6 * k + 6), slice(8 * k, 8 * k + 8)
    one = [RenderMesh(verts[v], faces[f] - 6 * k, label=1, uv=uv[v], texture=texture)]
    K = np.array([[800.0, 0, 32], [0, 800, 32], [0, 0, 1]])
    centre = s.centers[k] @ R.T + t
    img = render_scene(one, K, np.eye(3), [0, 0, 0.2] - centre, 64, 64, ambient=1.0)
    hit = img.label == 1
    assert hit.sum() > 20
    np.testing.assert_allclose(img.rgb[hit].mean(0), texture[0, k], atol=2)


def test_most_opaque_thins_evenly():
    opac = np.full(1000, 0.9)
    opac[:10] = 0.1
    keep = most_opaque(opac, 500)
    assert len(keep) == 500 and np.all(np.diff(keep) > 0) and keep.min() >= 10
    # Equal opacities: spread over the whole index range, not its first half.
    assert keep.max() > 900


def test_numbers_agree_with_the_evaluation(scene, small_result):
    from grag_jax.evaluation import evaluate_sequence, load_result

    seq, res = small_result
    report = evaluate_sequence(load_result(res), seq, icp_random_starts=0)["per_frame"]
    tracked = scene.layers[0]
    for key in ("cd_h_sq_cm2", "rot_err_deg", "trans_err_mm", "mpjpe_mm"):
        np.testing.assert_allclose(tracked.metrics[key], report[key], rtol=1e-9, err_msg=key)
