"""A small generated sequence: format, ground truth consistency, noise, and evaluation."""

from __future__ import annotations

import numpy as np
import pytest

from grag_jax.formats import open_sequence, validate_sequence
from grag_jax.synth import (
    MeshSDF,
    NoiseLevel,
    SynthConfig,
    generate_sequence,
    load_textured_mesh,
    perturb_masks,
    perturb_occluded_joints2d,
    with_mask_noise,
    with_occluded_joints,
)


@pytest.fixture(scope="module")
def clean_seq(tmp_path_factory):
    cfg = SynthConfig(
        object="bottle",
        num_frames=6,
        width=160,
        height=120,
        noise="none",
        seed=3,
        camera="orbit",
        num_gaussians=1500,
    )
    return generate_sequence(cfg, tmp_path_factory.mktemp("synth") / "bottle")


@pytest.fixture(scope="module")
def noisy_seq(tmp_path_factory):
    cfg = SynthConfig(
        object="printed_box",
        num_frames=6,
        width=160,
        height=120,
        noise="medium",
        seed=1,
        occlusion="heavy",
        num_gaussians=1500,
    )
    return generate_sequence(cfg, tmp_path_factory.mktemp("synth") / "box")


def test_sequences_validate(clean_seq, noisy_seq):
    assert validate_sequence(clean_seq) == []
    assert validate_sequence(noisy_seq) == []


def _in_image(uv, width, height):
    """Pixel centres at integers: the image spans [-0.5, size - 0.5)."""
    u, v = uv[..., 0], uv[..., 1]
    return (u >= -0.5) & (u < width - 0.5) & (v >= -0.5) & (v < height - 0.5)


def test_joints2d_are_projections_of_gt_joints(clean_seq):
    rd = open_sequence(clean_seq)
    gt = rd.ground_truth()
    xc = np.einsum("tij,tkj->tki", rd.R_wc, gt.joints3d) + rd.t_wc[:, None]
    uv = xc[..., :2] / xc[..., 2:] * rd.K[:, None, [0, 1], [0, 1]] + rd.K[:, None, :2, 2]
    np.testing.assert_allclose(rd.joints2d, uv, atol=1e-3)
    # Exact inputs: every joint the image shows is detected, none outside it.
    inside = _in_image(uv, rd.meta.width, rd.meta.height)
    assert np.all(rd.joints2d_conf[inside] > 0)
    np.testing.assert_array_equal(rd.joints2d_conf[~inside], 0.0)


def test_joints_outside_the_image_are_not_detected(tmp_path):
    # Zoomed in (focal length 3 x the width): the hand is partly outside the picture.
    cfg = SynthConfig(
        object="bottle",
        num_frames=3,
        width=64,
        height=48,
        noise="none",
        seed=3,
        focal_scale=3.0,
        num_gaussians=300,
    )
    rd = open_sequence(generate_sequence(cfg, tmp_path / "zoom"))
    uv, conf = rd.joints2d, rd.joints2d_conf
    inside = _in_image(uv, 64, 48)
    assert 0 < np.sum(~inside) < inside.size
    np.testing.assert_array_equal(conf[~inside], 0.0)
    assert np.all(conf[inside] > 0)


def test_masks_and_depth_agree_with_the_meshes(clean_seq):
    rd = open_sequence(clean_seq)
    gt = rd.ground_truth()
    mesh = load_textured_mesh(rd.gt_mesh_path, texture_size=None)
    sdf = MeshSDF(mesh.vertices, mesh.faces)
    hv = rd.gt_hand_vertices()
    from grag_jax.hand import default_hand

    faces = default_hand(rd.meta.hand_side).faces
    fb = rd.frames(0, rd.num_frames)
    for t in range(rd.num_frames):
        for mask, kind in ((fb.object_mask[t], "object"), (fb.hand_mask[t], "hand")):
            if mask.sum() == 0:
                continue
            vv, uu = np.nonzero(mask)
            z = fb.depth[t][mask].astype(np.float64)
            K = fb.K[t]
            pc = np.stack([(uu - K[0, 2]) / K[0, 0] * z, (vv - K[1, 2]) / K[1, 1] * z, z], 1)
            pw = (pc - fb.t_wc[t]) @ fb.R_wc[t]
            if kind == "object":
                local = (pw - gt.object_t[t]) @ gt.object_R[t] / gt.object_scale
                # On the object's surface (exact distances: what is left is the pixel sampling).
                assert np.percentile(np.abs(sdf(local)), 95) < 1.5e-3
            else:
                hand_sdf = MeshSDF(hv[t], faces)
                assert np.percentile(np.abs(hand_sdf(pw)), 95) < 1.5e-3
        # Projected object vertices that are in front of everything fall inside the mask.
        xw = mesh.vertices @ gt.object_R[t].T * gt.object_scale + gt.object_t[t]
        xc = xw @ fb.R_wc[t].T + fb.t_wc[t]
        u = np.round(xc[:, 0] / xc[:, 2] * fb.K[t, 0, 0] + fb.K[t, 0, 2]).astype(int)
        v = np.round(xc[:, 1] / xc[:, 2] * fb.K[t, 1, 1] + fb.K[t, 1, 2]).astype(int)
        ok = (u >= 0) & (u < 160) & (v >= 0) & (v < 120)
        u, v, zc = u[ok], v[ok], xc[ok, 2]
        visible = np.abs(fb.depth[t][v, u] - zc) < 1e-3
        assert visible.sum() > 50
        assert fb.object_mask[t][v[visible], u[visible]].mean() > 0.97


def test_hand_parameters_reproduce_vertices_and_contact(clean_seq):
    from grag_jax.hand import default_hand, posed_hand

    rd = open_sequence(clean_seq)
    gt = rd.ground_truth()
    v, j = posed_hand(
        default_hand(rd.meta.hand_side), gt.hand_betas, gt.hand_pose, gt.hand_global_orient
    )
    v = gt.hand_scale * v + gt.hand_transl[:, None]
    np.testing.assert_allclose(v, rd.gt_hand_vertices(), atol=2e-6)
    phase = np.asarray(rd.meta.source["phase"])
    assert gt.contact[phase == 2].all()  # holding the object while manipulating it
    assert gt.contact[0] == 0  # not yet touching at the start of the reach
    np.testing.assert_array_equal(rd.contact, gt.contact)  # noise "none"


def test_noise_levels_corrupt_inputs(noisy_seq):
    rd = open_sequence(noisy_seq)
    gt, init = rd.ground_truth(), rd.init()
    err = abs(init.object_scale / gt.object_scale - 1.0)
    assert 0.10 <= err <= 0.30
    # The asset is mis-sized (medium: 10-20 %) and gt.object_scale maps it to the true object.
    assert 0.10 <= abs(1.0 / gt.object_scale - 1.0) <= 0.20
    assert rd.meta.source["asset_size"] == pytest.approx(1.0 / gt.object_scale)
    assert np.abs(init.hand_transl - gt.hand_transl).max() > 1e-3
    assert np.any(rd.joints2d_conf < 1.0)


def test_evaluation_ground_truth_is_perfect_and_init_is_not(noisy_seq):
    import dataclasses

    from grag_jax.evaluation import evaluate_sequence, result_from_initialisation

    rd = open_sequence(noisy_seq)
    gt = rd.ground_truth()
    mesh = load_textured_mesh(rd.gt_mesh_path, texture_size=None)
    # Ground truth is a result too: the true object shape, in asset coordinates.
    perfect = dataclasses.replace(gt, object_points=mesh.vertices / gt.object_scale)
    s = evaluate_sequence(perfect, noisy_seq, icp_random_starts=0)["summary"]
    assert s["mpjpe_mm"] == pytest.approx(0.0, abs=1e-6)
    assert s["cd_sq_cm2"] == pytest.approx(0.0, abs=1e-9) and s["f10_pct"] == 100.0
    # HOLD's CD_h compares two independent 3000-point subsets, so even the truth scores the
    # subsampling floor (about the squared vertex spacing), not zero.
    assert s["cd_h_sq_cm2"] < 0.3
    assert s["mrrpe_ho_mm"] == pytest.approx(0.0, abs=1e-6)
    assert s["rot_err_deg"] == pytest.approx(0.0, abs=1e-4)
    i = evaluate_sequence(result_from_initialisation(noisy_seq), noisy_seq, icp_random_starts=0)[
        "summary"
    ]
    assert i["mpjpe_mm"] > 1.0 and i["cd_h_sq_cm2"] > 3 * s["cd_h_sq_cm2"]
    assert i["scale_err_pct"] >= 10.0
    assert i["success"] == 1.0


def test_validate_checks_that_the_gt_scale_maps_the_asset_to_the_mesh(noisy_seq, tmp_path):
    import shutil

    seq = tmp_path / "seq"
    shutil.copytree(noisy_seq, seq)
    gt_file = seq / "gt" / "gt.npz"
    arrays = dict(np.load(gt_file))
    # A scale 30 % off the one that maps the asset to the true object.
    arrays["object_scale"] = np.asarray(1.3 * arrays["object_scale"])
    np.savez(gt_file, **arrays)
    problems = validate_sequence(seq)
    assert len(problems) == 1 and "object_scale" in str(problems[0])


def test_eval_scale_error_compares_world_sizes(noisy_seq):
    from grag_jax.evaluation import evaluate_sequence, result_from_initialisation

    rd = open_sequence(noisy_seq)
    gt, init = rd.ground_truth(), rd.init()
    init_result = result_from_initialisation(noisy_seq)
    report = evaluate_sequence(init_result, noisy_seq, icp_random_starts=0)
    # World sizes: the asset at init.object_scale against the asset at gt.object_scale (= the
    # true object); not the bare init scale, which is off by the asset's own size error too.
    world_size_error = abs(init.object_scale / gt.object_scale - 1.0)
    assert report["summary"]["scale_err_pct"] == pytest.approx(100.0 * world_size_error)
    assert abs(init.object_scale - 1.0) != pytest.approx(world_size_error, abs=0.01)


def _disk_masks(h=96, w=128):
    """An object disk and a hand disk that touches it: disjoint exact masks."""
    yy, xx = np.mgrid[:h, :w]
    obj = (yy - 48) ** 2 + (xx - 50) ** 2 < 25**2
    hand = ((yy - 48) ** 2 + (xx - 88) ** 2 < 16**2) & ~obj
    return {"object": obj, "right": hand}


def test_mask_errors_move_the_outline_and_keep_masks_disjoint():
    import cv2

    masks = _disk_masks()
    exact = perturb_masks(
        np.random.default_rng(0), NoiseLevel(), masks, {"object": 0.0, "right": 0.0}
    )
    for name in masks:
        np.testing.assert_array_equal(exact[name], masks[name])
    level = NoiseLevel(mask_boundary_px=1.5)
    noisy = perturb_masks(np.random.default_rng(0), level, masks, {"object": 0.0, "right": 0.0})
    assert not np.any(noisy["object"] & noisy["right"])
    for name, m in masks.items():
        changed = noisy[name] ^ m
        assert changed.sum() > 10
        # Only a band around the outline changes: every changed pixel is within 4 std
        # (+ 1 px of the distance transform) of the true outline.
        u8 = m.astype(np.uint8)
        to_outline = np.minimum(
            cv2.distanceTransform(1 - u8, cv2.DIST_L2, 5), cv2.distanceTransform(u8, cv2.DIST_L2, 5)
        )
        assert to_outline[changed].max() <= 4 * 1.5 + 1.0
    # A bias grows (+) or shrinks (-) a mask by about that many pixels of its outline.
    grown = perturb_masks(
        np.random.default_rng(1), NoiseLevel(), masks, {"object": 2.0, "right": -2.0}
    )
    perimeter = 2 * np.pi * 25
    assert grown["object"].sum() - masks["object"].sum() == pytest.approx(2 * perimeter, rel=0.2)
    assert grown["right"].sum() < masks["right"].sum()
    # A grown hand does not take pixels that are truly the object's.
    assert not np.any(grown["right"] & masks["object"])


def test_mask_noise_changes_the_masks_alone(tmp_path):
    base = dict(object="bottle", num_frames=3, width=96, height=72, seed=4, num_gaussians=300)
    plain = open_sequence(generate_sequence(SynthConfig(noise="light", **base), tmp_path / "a"))
    noisy_cfg = SynthConfig(noise=with_mask_noise("light", 1.5), **base)
    noisy = open_sequence(generate_sequence(noisy_cfg, tmp_path / "b"))
    assert validate_sequence(noisy.root) == []
    a, b = plain.frames(0, 3), noisy.frames(0, 3)
    for field in ("rgb", "depth", "joints2d", "joints2d_conf"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    np.testing.assert_array_equal(plain.init().object_R, noisy.init().object_R)
    assert np.sum(a.object_mask ^ b.object_mask) > 0
    assert np.sum(a.hand_mask ^ b.hand_mask) > 0
    assert noisy.meta.source["config"]["noise"]["mask_boundary_px"] == 1.5
    assert with_mask_noise("light", 0) == "light"


def test_hidden_joints_are_those_behind_another_surface():
    from grag_jax.synth import RenderResult
    from grag_jax.synth._generate import _joints_hidden

    h, w = 8, 8
    label = np.zeros((h, w), np.int16)
    depth = np.full((h, w), 2.0, np.float32)  # the backdrop, behind everything
    label[:, 2], depth[:, 2] = 1, 0.50  # the object
    label[:, 4], depth[:, 4] = 2, 0.49  # the hand's own skin
    render = RenderResult(
        rgb=np.zeros((h, w, 3), np.uint8), depth=depth, label=label, face=label, bary=None
    )
    # Joints at columns 2 (behind / on the object), 4 (under its skin / behind its palm), 6.
    uv = np.array([[2.0, 3.0], [2.0, 3.0], [4.0, 3.0], [4.0, 3.0], [6.0, 3.0]])
    z = np.array([0.56, 0.502, 0.50, 0.56, 0.60])
    joints = np.zeros((5, 3))
    vertices = np.array([[0.0, 0.0, 0.004]])  # every joint 4 mm under the skin
    hidden = _joints_hidden(render, 2, uv, z, joints, vertices)
    np.testing.assert_array_equal(hidden, [True, False, False, True, False])


def test_occluded_joints_are_guessed_at_half_confidence():
    rng = np.random.default_rng(0)
    uv = rng.uniform(0, 100, size=(4, 21, 2))
    detected = uv + 1.0
    conf = np.full((4, 21), 0.8, np.float32)
    conf[0, 0] = 0.0  # not detected: stays so
    occluded = np.zeros((4, 21), bool)
    occluded[:, :5] = True
    same = perturb_occluded_joints2d(rng, NoiseLevel(), uv, detected, conf, occluded)
    np.testing.assert_array_equal(same[0], detected)
    np.testing.assert_array_equal(same[1], conf)
    level = NoiseLevel(joints2d_occluded_sigma_px=12.0)
    j, c = perturb_occluded_joints2d(rng, level, uv, detected, conf, occluded)
    np.testing.assert_array_equal(j[:, 5:], detected[:, 5:])
    np.testing.assert_array_equal(c[:, 5:], conf[:, 5:])
    np.testing.assert_allclose(c[:, :5][occluded[:, :5] & (conf[:, :5] > 0)], 0.4)
    assert c[0, 0] == 0.0
    err = np.linalg.norm(j[:, 1:5] - uv[:, 1:5], axis=-1)
    assert 8.0 < np.sqrt(np.mean(err**2) / 2) < 16.0


def test_occluded_joints_change_the_hidden_detections_alone(tmp_path):
    base = dict(object="printed_box", num_frames=3, width=96, height=72, seed=5, num_gaussians=300)
    cfg = SynthConfig(noise=with_occluded_joints("light", 12.0), occlusion="heavy", **base)
    plain_heavy = SynthConfig(noise="light", occlusion="heavy", **base)
    plain = open_sequence(generate_sequence(plain_heavy, tmp_path / "a2"))
    occ = open_sequence(generate_sequence(cfg, tmp_path / "b"))
    hidden = np.load(occ.root / "gt" / "observations.npz")["joints2d_hidden"]
    assert 0 < hidden.sum() < hidden.size
    seen = ~hidden
    np.testing.assert_array_equal(plain.joints2d[seen], occ.joints2d[seen])
    np.testing.assert_array_equal(plain.joints2d_conf[seen], occ.joints2d_conf[seen])
    redrawn = hidden & (plain.joints2d_conf > 0)
    np.testing.assert_allclose(occ.joints2d_conf[redrawn], 0.5 * plain.joints2d_conf[redrawn])
    a, b = plain.frames(0, 3), occ.frames(0, 3)
    for field in ("rgb", "depth", "object_mask", "hand_mask"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert with_occluded_joints("light", 0) == "light"


def test_files_do_not_depend_on_jax_x64(tmp_path):
    """The generator writes the same bytes with JAX's x64 switched off (the command line's
    setting) as with it on (this suite's): ground truth depends on the config alone."""
    import hashlib

    import jax

    cfg = SynthConfig(object="printed_box", num_frames=3, width=64, height=48, noise="medium")
    digests = []
    for x64 in (False, True):
        with jax.enable_x64(x64):
            root = generate_sequence(cfg, tmp_path / f"x64_{x64}")
        files = sorted(p for p in root.rglob("*") if p.is_file())
        digests.append({p.relative_to(root): hashlib.sha1(p.read_bytes()).digest() for p in files})
    assert len(digests[0]) > 10
    assert digests[0] == digests[1]
