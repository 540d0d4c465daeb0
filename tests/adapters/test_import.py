"""Import from the upstream layouts: each conversion checked on a known 3D point's pixel."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import FX, FY, H, W, h, processed_K, project, w
from scipy.spatial.transform import Rotation

from grag_jax.adapters import AdapterError, import_sequence
from grag_jax.formats import open_sequence, validate_sequence
from grag_jax.geometry import project_points
from grag_jax.hand import default_hand, hand_forward


def _import(scene, out, **kwargs):
    args = {
        k: scene.paths[k]
        for k in (
            "frames",
            "object_masks",
            "hand_masks",
            "da3",
            "dynhamr",
            "sam3d_ply",
            "sam3d_poses",
        )
    }
    args.update(kwargs)
    return import_sequence(out, **args)


@pytest.fixture(scope="module")
def imported(shared_scene, tmp_path_factory):
    out = tmp_path_factory.mktemp("seq") / "seq"
    _import(shared_scene, out)
    return shared_scene, open_sequence(out), out


def test_result_is_valid(imported):
    _, reader, out = imported
    assert validate_sequence(out) == []
    assert reader.meta.num_frames == 4
    assert (reader.meta.width, reader.meta.height) == (W, H)
    assert reader.meta.depth_kind == "pointmap"


def test_da3_point_projects_to_the_same_pixel(imported):
    scene, reader, _ = imported
    rng = np.random.default_rng(5)
    X = rng.normal(size=(10, 3)) * 0.05  # world points near the origin, ~0.5 m in front
    for t in range(scene.n):
        # Before: DA3's own camera at its processed resolution, mapped to full-size pixels.
        uv_p = project(processed_K(), scene.R_wc[t], scene.t_wc[t], X)
        expected = (uv_p + 0.5) * np.array([W / w, H / h]) - 0.5
        uv, _, valid = project_points(reader.K[t], reader.R_wc[t], reader.t_wc[t], X)
        assert np.all(valid)
        np.testing.assert_allclose(np.asarray(uv), expected, atol=1e-4)  # float32 in the npz


def test_da3_pointmap_backprojects_the_depth(imported):
    scene, reader, out = imported
    pm = np.load(out / "pointmap.npy")
    assert pm.shape == (4, H, W, 3)
    np.testing.assert_allclose(pm[..., 2], scene.depth_plane, rtol=1e-6)
    # Each stored point re-projects to its own pixel through the stored intrinsics.
    v, u = np.mgrid[0:H, 0:W]
    K = reader.K[2]
    uv = pm[2][..., :2] / pm[2][..., 2:3] * np.array([K[0, 0], K[1, 1]]) + K[:2, 2]
    np.testing.assert_allclose(uv[..., 0], u, atol=1e-4)
    np.testing.assert_allclose(uv[..., 1], v, atol=1e-4)
    batch = reader.frames(0, 2)
    np.testing.assert_allclose(batch.depth, scene.depth_plane, rtol=1e-6)


def _dynhamr_pixels(scene):
    """Hand joints in pixels, computed entirely in Dyn-HaMR's conventions and world."""
    model = default_hand("right")
    out = hand_forward(
        model, scene.hand["betas"], scene.hand["pose"], scene.hand["orient"], scene.hand["transl"]
    )
    joints = np.asarray(out.joints)
    R_dh = scene.R_wc @ scene.A.T
    t_dh = scene.t_wc - np.einsum("tij,j->ti", R_dh, scene.a)
    K = np.array([[FX, 0, 23.2], [0, FY, 17.9], [0, 0, 1.0]])
    return np.stack([project(K, R_dh[t], t_dh[t], joints[t]) for t in range(scene.n)])


def test_dynhamr_hand_projects_to_the_same_pixel(imported):
    scene, reader, _ = imported
    expected = _dynhamr_pixels(scene)
    init = reader.init()
    # The right-hand track (track 1) was chosen, its articulation copied unchanged.
    np.testing.assert_allclose(init.hand_pose, scene.hand["pose"], atol=1e-12)
    np.testing.assert_allclose(init.hand_betas, scene.hand["betas"], atol=1e-12)
    out = hand_forward(
        default_hand("right"),
        init.hand_betas,
        init.hand_pose,
        init.hand_global_orient,
        init.hand_transl,
        init.hand_scale,
    )
    # The hand now lives in DA3's world and is seen through DA3's cameras.
    for t in range(scene.n):
        uv, _, _ = project_points(reader.K[t], reader.R_wc[t], reader.t_wc[t], out.joints[t])
        np.testing.assert_allclose(np.asarray(uv), expected[t], atol=2e-3)
    # The stored 2D joints are those projections (float32 on disk).
    np.testing.assert_allclose(reader.joints2d, expected, atol=2e-3)
    inside = (
        (expected[..., 0] >= -0.5)
        & (expected[..., 0] < W - 0.5)
        & (expected[..., 1] >= -0.5)
        & (expected[..., 1] < H - 0.5)
    )
    np.testing.assert_array_equal(reader.joints2d_conf, inside.astype(np.float32))


def test_dynhamr_cameras_option(shared_scene, tmp_path):
    out = _import(
        shared_scene, tmp_path / "seq", cameras="dynhamr", depth_kind="depth", joints2d="none"
    )
    assert validate_sequence(out) == []
    reader = open_sequence(out)
    init = reader.init()
    np.testing.assert_allclose(init.hand_transl, shared_scene.hand["transl"], atol=1e-12)
    np.testing.assert_allclose(init.hand_global_orient, shared_scene.hand["orient"], atol=1e-12)
    assert np.all(reader.joints2d_conf == 0)
    assert reader.meta.depth_kind == "depth"


def test_sam3d_object_point_projects_to_the_same_pixel(imported):
    scene, reader, _ = imported
    init = reader.init()
    x = scene.object_points
    for t in range(scene.n):
        # Before: PyTorch3D row-vector layout, X = (s x) @ R + T, in PyTorch3D camera axes
        # (x left, y up), where a pixel is u = cx - fx X / Z, v = cy - fy Y / Z.
        R = Rotation.from_quat(scene.sam3d["rotation"][t], scalar_first=True).as_matrix()
        Xp = (scene.sam3d["scale"][t] * x) @ R + scene.sam3d["translation"][t]
        K = reader.K[t]
        expected = np.stack(
            [K[0, 2] - K[0, 0] * Xp[:, 0] / Xp[:, 2], K[1, 2] - K[1, 1] * Xp[:, 1] / Xp[:, 2]],
            axis=-1,
        )
        Xw = init.object_scale * x @ init.object_R[t].T + init.object_t[t]
        uv, _, valid = project_points(K, reader.R_wc[t], reader.t_wc[t], Xw)
        assert np.all(valid)
        np.testing.assert_allclose(np.asarray(uv), expected, atol=1e-4)
    assert init.object_scale == pytest.approx(1.3)


def test_mask_proximity_contact(imported):
    _, reader, _ = imported
    # Masks touch in frames 0-1 and are 6 px apart afterwards.
    np.testing.assert_array_equal(reader.contact, [1, 1, 0, 0])


def test_vlm_contact_and_video_resampling(shared_scene, tmp_path):
    import cv2

    scene = shared_scene
    # A 20 fps video of 7 frames (0.3 s): resampled to 10 fps it gives source frames 0, 2, 4, 6.
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 20.0, (W, H))
    for i in range(7):
        writer.write(np.full((H, W, 3), 30 * i, np.uint8))
    writer.release()
    # DA3 and Dyn-HaMR ran on every source frame: 7 entries, of which 0, 2, 4, 6 are used.
    da3 = dict(np.load(scene.paths["da3"]))
    for key in ("depth", "conf", "extrinsics", "intrinsics"):
        da3[key] = np.concatenate([da3[key], da3[key], da3[key][:1]])[[0, 4, 1, 5, 2, 6, 3]]
    np.savez(tmp_path / "results7.npz", **da3)
    dh = dict(np.load(scene.paths["dynhamr"]))
    for key in ("trans", "root_orient", "pose_body", "is_right", "cam_R", "cam_t"):
        dh[key] = np.concatenate([dh[key], dh[key], dh[key][:, :1]], axis=1)[
            :, [0, 4, 1, 5, 2, 6, 3]
        ]
    np.savez(tmp_path / "dh7.npz", **dh)
    vlm = tmp_path / "vlm.json"
    vlm.write_text(
        json.dumps(
            {
                "timeline_reasoning": "...",
                "contact_intervals": [{"start_sec": 0.15, "end_sec": 0.25}],
                "no_contact_before_sec": 0.1,
            }
        )
    )
    out = _import(
        scene,
        tmp_path / "seq",
        frames=video,
        da3=tmp_path / "results7.npz",
        dynhamr=tmp_path / "dh7.npz",
        contact=vlm,
    )
    assert validate_sequence(out) == []
    reader = open_sequence(out)
    assert reader.meta.source["source_frame_indices"] == [0, 2, 4, 6]
    np.testing.assert_allclose(reader.meta.source["frame_times"], [0, 0.1, 0.2, 0.3])
    np.testing.assert_array_equal(reader.contact, [0, 0, 1, 0])
    rgb = reader.frames(0, 4).rgb
    np.testing.assert_allclose(rgb.reshape(4, -1).mean(1), [0, 60, 120, 180], atol=4)
    # The cameras of frames 0..3 are the ones DA3 computed for source frames 0, 2, 4, 6.
    ref = open_sequence(_import(scene, tmp_path / "ref", depth_kind="depth"))
    np.testing.assert_allclose(reader.R_wc, ref.R_wc, atol=1e-12)
    np.testing.assert_allclose(reader.init().hand_transl, ref.init().hand_transl, atol=1e-9)


def test_flipped_sam3d_frame_is_repaired(shared_scene, tmp_path):
    scene = shared_scene
    poses = dict(np.load(scene.paths["sam3d_poses"]))
    # Slow object: all frames near frame 0's rotation, then flip frame 2 by a half turn about
    # the object's own z axis (in the row-vector layout: R -> Rz(pi) R).
    q0 = poses["rotation"][0]
    R0 = Rotation.from_quat(q0, scalar_first=True)
    rots = [Rotation.from_rotvec([0.0, 0.05 * i, 0.0]) * R0 for i in range(scene.n)]
    flip = Rotation.from_rotvec([0.0, 0.0, np.pi])
    rots[2] = flip * rots[2]
    poses["rotation"] = np.stack([r.as_quat(scalar_first=True) for r in rots])
    np.savez(tmp_path / "poses.npz", **poses)
    out = _import(scene, tmp_path / "seq", sam3d_poses=tmp_path / "poses.npz", joints2d="none")
    reader = open_sequence(out)
    assert reader.meta.source["sam3d"]["flipped_frames"] == [2]
    R = reader.init().object_R
    angles = [
        np.degrees(np.arccos(np.clip((np.trace(R[i].T @ R[i + 1]) - 1) / 2, -1, 1)))
        for i in range(scene.n - 1)
    ]
    assert max(angles) < 10.0


def test_errors_name_the_file_and_field(shared_scene, tmp_path):
    scene = shared_scene
    bad = dict(np.load(scene.paths["dynhamr"]))
    del bad["cam_R"]
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(AdapterError, match=r"bad\.npz: missing field 'cam_R'"):
        _import(scene, tmp_path / "seq", dynhamr=tmp_path / "bad.npz")
    da3 = dict(np.load(scene.paths["da3"]))
    da3["depth"] = da3["depth"][:3]
    np.savez(tmp_path / "short.npz", **da3)
    with pytest.raises(AdapterError, match="intrinsics"):
        _import(scene, tmp_path / "seq", da3=tmp_path / "short.npz")
    with pytest.raises(AdapterError, match="no left-hand track"):
        bad = dict(np.load(scene.paths["dynhamr"]))
        bad["is_right"] = np.ones_like(bad["is_right"])
        np.savez(tmp_path / "allright.npz", **bad)
        _import(
            scene,
            tmp_path / "seq",
            dynhamr=tmp_path / "allright.npz",
            hand_side="left",
            hand_model=default_hand("left"),
        )
    assert not (tmp_path / "seq").exists()


def test_cli_import_then_validate(shared_scene, tmp_path, capsys):
    from grag_jax.cli._main import main

    p = shared_scene.paths
    out = tmp_path / "seq"
    argv = [
        "import",
        "video",
        str(out),
        "--frames",
        str(p["frames"]),
        "--object-masks",
        str(p["object_masks"]),
        "--hand-masks",
        str(p["hand_masks"]),
        "--da3",
        str(p["da3"]),
        "--dynhamr",
        str(p["dynhamr"]),
        "--sam3d-ply",
        str(p["sam3d_ply"]),
        "--sam3d-poses",
        str(p["sam3d_poses"]),
        "--depth-kind",
        "depth",
        "--contact-dilation",
        "5",
    ]
    assert main(argv) == 0
    assert "imported and valid" in capsys.readouterr().out
    assert main(["validate", str(out)]) == 0
    # A 5x5 dilation flags gaps of up to 3 px: the 6 px gap of frames 2-3 stays no-contact.
    np.testing.assert_array_equal(open_sequence(out).contact, [1, 1, 0, 0])
    # Importing again without --overwrite fails with a message, not a traceback.
    assert main(argv) == 2
    message = capsys.readouterr().out
    assert "already exists" in message and "pass --overwrite" in message
    assert "overwrite=True" not in message
