"""Two hands in the viewers: the scene's layers carry both hands of a two-hand folder and of a
two-hand result, the overlay video draws the second hand in its lighter shade, the Rerun
recording logs it, and each hand gets its MPJPE."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from grag_jax import formats

#: The left hand sits this far from the right one, along the camera's x axis (metres).
LEFT_SHIFT = -0.07


def _posed(side, state):
    """World vertices and joints of ``state``'s hand with the procedural ``side`` hand."""
    from grag_jax.hand import default_hand, posed_hand

    verts, joints = posed_hand(
        default_hand(side), state.hand_betas, state.hand_pose, state.hand_global_orient
    )
    world = lambda x: state.hand_scale * np.asarray(x) + state.hand_transl[:, None]  # noqa: E731
    return world(verts), world(joints)


@pytest.fixture(scope="module")
def two_hands(small_result, tmp_path_factory):
    """(two-hand folder, two-hand result folder): the viewer's small sequence with a left hand
    added beside the right one (its own init and ground truth, true vertices for both), and a
    result of both hands (the initialisation with the left hand's fingers bent further)."""
    from grag_jax.evaluation import results_from_initialisation, save_result

    seq, _ = small_result
    reader = formats.open_sequence(seq)
    n = reader.num_frames
    batch = reader.frames(0, n)
    # Beside the right hand in the picture: along the first camera's x axis.
    shift = reader.R_wc[0].T @ np.array([LEFT_SHIFT, 0.0, 0.0])
    moved = lambda st: dataclasses.replace(st, hand_transl=st.hand_transl + shift)  # noqa: E731
    init = {"right": reader.init(), "left": moved(reader.init())}
    truth = {"right": reader.ground_truth(), "left": moved(reader.ground_truth())}
    left_verts, left_joints = _posed("left", truth["left"])
    truth["left"] = dataclasses.replace(truth["left"], joints3d=left_joints)
    vertices = {"right": reader.gt_hand_vertices(), "left": left_verts.astype(np.float32)}
    if vertices["right"] is None:
        vertices["right"] = _posed("right", truth["right"])[0].astype(np.float32)
    left_mask = np.zeros_like(batch.hand_mask)
    left_mask[:, :8, :8] = True
    files = {}
    if reader.gt_mesh_path is not None and reader.gt_mesh_path.is_file():
        files[reader.meta.gt_object_mesh] = reader.gt_mesh_path
    meta = dataclasses.replace(reader.meta, hands=("left", "right"), hand_side="right")
    root = tmp_path_factory.mktemp("two_hands")
    two = formats.write_sequence(
        root / "sequence",
        meta,
        rgb=batch.rgb,
        object_mask=batch.object_mask,
        hand_mask={"left": left_mask, "right": batch.hand_mask},
        depth=batch.depth,
        K=reader.K,
        R_wc=reader.R_wc,
        t_wc=reader.t_wc,
        joints2d={"left": batch.joints2d, "right": batch.joints2d},
        joints2d_conf={"left": batch.joints2d_conf, "right": batch.joints2d_conf},
        init=init,
        gaussians=formats.read_gaussian_ply(reader.gaussians_path),
        contact={"left": np.zeros(n), "right": reader.contact},
        ground_truth=truth,
        gt_hand_vertices=vertices,
        files=files,
    )
    results = results_from_initialisation(two)
    bent = dataclasses.replace(results["left"], hand_pose=results["left"].hand_pose + 0.2)
    results["left"] = dataclasses.replace(
        bent, joints3d=_posed("left", bent)[1], hand_vertices=None
    )
    out = save_result(root / "both", results).parent
    return two, out


@pytest.fixture(scope="module")
def scene(two_hands):
    from grag_jax.viewer import load_scene

    seq, res = two_hands
    return load_scene([res], seq)


def test_init_and_ground_truth_layers_carry_both_hands(scene, two_hands):
    from grag_jax.hand import default_hand

    seq, _ = two_hands
    reader = formats.open_sequence(seq)
    n = reader.num_frames
    right, left = default_hand("right"), default_hand("left")
    assert not np.array_equal(scene.faces("left"), scene.faces("right"))  # re-wound
    for la in scene.layers:
        assert la.side == "right" and set(la.other_hands) == {"left"}, la.name
        for side, model in (("right", right), ("left", left)):
            verts, joints = la.hands[side]
            assert verts.shape == (n, model.num_vertices, 3) and joints.shape == (n, 21, 3)
            np.testing.assert_array_equal(scene.faces(side), np.asarray(model.faces))
    init = scene.layer("init")
    expected, _ = _posed("left", reader.hand_view("left").init())
    np.testing.assert_allclose(init.hands["left"][0], expected, atol=1e-5)
    expected, _ = _posed("right", reader.init())
    np.testing.assert_allclose(init.hand_vertices, expected, atol=1e-5)
    gt = scene.layer("ground truth")
    stored = reader.hand_view("left").gt_hand_vertices()
    np.testing.assert_array_equal(gt.hands["left"][0], stored)
    np.testing.assert_allclose(
        gt.hands["left"][1], reader.hand_view("left").ground_truth().joints3d
    )


def test_a_two_hand_result_loads_with_both_hands_and_per_hand_mpjpe(scene, two_hands):
    from grag_jax.evaluation import load_hand_results

    both, init = scene.layer("both"), scene.layer("init")
    # The right hand is the initialisation's; the left one is posed from its parameters with
    # the left model (the result stores no left vertices).
    np.testing.assert_allclose(both.hand_vertices, init.hand_vertices, atol=1e-5)
    expected, _ = _posed("left", load_hand_results(two_hands[1])["left"])
    np.testing.assert_allclose(both.hands["left"][0], expected, atol=1e-5)
    assert np.abs(both.hands["left"][0] - init.hands["left"][0]).max() > 0.005
    # The hand_side hand's metrics as before; each hand's MPJPE on top.
    np.testing.assert_array_equal(both.metrics["mpjpe_mm"], both.metrics["mpjpe_mm_right"])
    np.testing.assert_array_equal(init.metrics["mpjpe_mm"], init.metrics["mpjpe_mm_right"])
    assert np.all(both.metrics["mpjpe_mm_left"] > init.metrics["mpjpe_mm_left"] + 1.0)
    for key in ("cd_h_sq_cm2", "rot_err_deg", "trans_err_mm"):
        assert np.all(np.isfinite(both.metrics[key])), key


def test_per_hand_mpjpe_agrees_with_the_evaluation(scene, two_hands):
    from grag_jax.evaluation import evaluate_hands, load_hand_results

    seq, res = two_hands
    report = evaluate_hands(load_hand_results(res), seq, icp_random_starts=0)["per_frame"]
    both = scene.layer("both")
    for side in ("left", "right"):
        np.testing.assert_allclose(
            both.metrics[f"mpjpe_mm_{side}"], report[side]["mpjpe_mm"], rtol=1e-9
        )


def test_a_single_hand_result_on_a_two_hand_folder_is_its_hand_side(two_hands, tmp_path):
    from grag_jax.evaluation import result_from_initialisation, save_result
    from grag_jax.viewer import load_scene

    seq, _ = two_hands
    res = save_result(tmp_path / "one", result_from_initialisation(seq)).parent
    scene = load_scene([res], seq, with_metrics=False)
    one = scene.layer("one")
    assert one.side == "right" and one.other_hands == {}
    np.testing.assert_allclose(one.hand_vertices, scene.layer("init").hand_vertices, atol=1e-5)
    assert set(scene.layer("init").hands) == {"left", "right"}


def test_overlay_draws_the_second_hand_in_its_shade(scene):
    from grag_jax.synth import RenderMesh, render_scene
    from grag_jax.viewer import (
        HAND_LABEL,
        OTHER_HAND_LABEL,
        OVERLAY_ALPHA,
        other_hand_color,
        overlay_frame,
        overlay_panel,
    )

    reader = scene.sequence
    both = scene.layer("both")
    light = np.asarray(other_hand_color(both.color), float)
    own = np.asarray(both.color, float)
    direction = lambda c: c / np.linalg.norm(c, axis=-1, keepdims=True)  # noqa: E731
    seen = 0
    for i in range(scene.num_frames):
        rgb = scene.frame_rgb(i)
        image, label = overlay_panel(scene, both, i, rgb)
        # Where the left hand's mesh alone projects.
        alone = render_scene(
            [RenderMesh(both.hands["left"][0][i], scene.faces("left"), label=1)],
            reader.K[i],
            reader.R_wc[i],
            reader.t_wc[i],
            rgb.shape[1],
            rgb.shape[0],
        ).label
        other = label == OTHER_HAND_LABEL
        assert not np.any(other & (alone == 0))
        if other.sum() < 30:
            continue
        seen += 1
        assert (label == HAND_LABEL).sum() > 30  # the right hand too
        # The rendered colour under the blend is the lighter shade (times the shading).
        drawn = (image[other] - (1 - OVERLAY_ALPHA) * rgb[other].astype(float)) / OVERLAY_ALPHA
        to_light = (direction(drawn) @ direction(light)).mean()
        to_own = (direction(drawn) @ direction(own)).mean()
        assert to_light > 0.995 and to_light > to_own + 0.02, (to_light, to_own)
        # The video's frame shows it (the panel of this layer, after the init panel).
        frame = overlay_frame(scene, i, [scene.layer("init"), both])
        panel = frame[:, rgb.shape[1] :]
        np.testing.assert_array_equal(
            panel[other & (np.arange(rgb.shape[0])[:, None] > 20)],
            image[other & (np.arange(rgb.shape[0])[:, None] > 20)],
        )
    assert seen >= 2


def test_rerun_recording_logs_both_hands(scene, tmp_path, monkeypatch):
    rr = pytest.importorskip("rerun", reason="the viewer extra (rerun-sdk) is not installed")
    from grag_jax.viewer import other_hand_color, write_recording

    logged: dict[str, list] = {}
    log = rr.RecordingStream.log

    def spy(self, path, entity, *args, **kwargs):
        logged.setdefault(path, []).append(entity)
        return log(self, path, entity, *args, **kwargs)

    monkeypatch.setattr(rr.RecordingStream, "log", spy)
    write_recording(scene, tmp_path / "two.rrd", progress=False)
    n = scene.num_frames
    for la in scene.layers:
        key = la.name.replace(" ", "_")
        for suffix, side in (("", "right"), ("_left", "left")):
            meshes = logged[f"world/{key}/hand{suffix}"]
            assert [type(m).__name__ for m in meshes] == ["Mesh3D"] * n
            assert len(logged[f"world/{key}/joints{suffix}"]) == n
            assert len(logged[f"world/{key}/bones{suffix}"]) == n
            mesh = meshes[-1]
            positions = mesh.vertex_positions.as_arrow_array().flatten().to_numpy()
            np.testing.assert_allclose(positions.reshape(-1, 3), la.hands[side][0][-1], atol=1e-6)
            albedo = mesh.albedo_factor.as_arrow_array().to_numpy(zero_copy_only=False)
            rgba = int(albedo[0]).to_bytes(4, "big")
            assert tuple(rgba[:3]) == la.hand_color(side)
        assert la.hand_color("left") == other_hand_color(la.color) != la.color
    assert "metrics/mpjpe_mm_left/both" in logged


def test_browser_viewer_sends_both_hands(scene):
    pytest.importorskip("viser", reason="the viewer extra (viser) is not installed")
    import socket

    from grag_jax.viewer import ViewerApp, layer_key, start_server

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = ViewerApp(scene, start_server("127.0.0.1", port))
    try:
        tree = app.server.scene._handle_from_node_name
        app.slider.value = 3
        for la in scene.layers:
            h = app.nodes[layer_key(la.name)]
            left = h["other_hands"]["left"]
            for part in ("hand", "joints", "bones"):
                assert tree.get(left[part].name) is left[part], (la.name, part)
                assert left[part].name.startswith(h["group"].name)
            verts, joints = la.hands["left"]
            np.testing.assert_allclose(left["hand"].vertices, verts[3], atol=1e-6)
            np.testing.assert_allclose(np.array(left["joints"].points), joints[3], atol=1e-6)
            np.testing.assert_array_equal(left["hand"].faces, scene.faces("left"))
            assert tuple(left["hand"].color) == la.hand_color("left") != la.color
            np.testing.assert_allclose(h["hand"].vertices, la.hand_vertices[3], atol=1e-6)
            assert left["hand"].visible == h["hand"].visible == (la.kind == "result")
        app.part_toggles["hand"].value = False
        assert not any(h["other_hands"]["left"]["hand"].visible for h in app.nodes.values())
        app.part_toggles["hand"].value = True
        assert "MPJPE L" in app.numbers.content and "MPJPE R" in app.numbers.content
    finally:
        app.close()


def test_tracking_montage_draws_the_second_hands_skeleton(two_hands, tmp_path):
    from grag_jax.evaluation import load_hand_results
    from grag_jax.tracker import draw_tracking, overlay_montage

    seq, res = two_hands
    reader = formats.open_sequence(seq)
    results = load_hand_results(res)
    batch = reader.frames(0, 1)
    args = (batch.rgb[0], batch.K[0], batch.R_wc[0], batch.t_wc[0], results["right"], 0)
    points = np.zeros((1, 3))
    one = draw_tracking(*args, points)
    two = draw_tracking(*args, points, other_hands=[results["left"].joints3d])
    shade = np.array([0, 140, 150])
    added = np.any(one != two, axis=-1)
    # Anti-aliased lines: every changed pixel moved toward the shade, the lines' cores are it.
    to_shade = lambda img: np.abs(img[added].astype(int) - shade).sum(-1)  # noqa: E731
    assert added.sum() > 20 and np.all(to_shade(two) < to_shade(one))
    assert (to_shade(two) <= 3).sum() >= 5
    png = overlay_montage(reader, {"both": results}, points, tmp_path / "m.png", num_frames=1)
    grid = formats.read_image(png, color=True)
    np.testing.assert_array_equal(grid[:, :, :3][20:], two[20:])
