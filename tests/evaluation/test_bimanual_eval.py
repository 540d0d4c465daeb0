"""Two-hand evaluation: each hand scored by the single-hand metrics, the hand-hand MRRPE, the
combined figures, the two-hand result.npz, and ``grag-jax eval`` on a two-hand folder."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from grag_jax import formats
from grag_jax.evaluation import (
    OBJECT_METRICS,
    evaluate_hands,
    evaluate_sequence,
    load_hand_results,
    load_result,
    results_from_initialisation,
    save_result,
)

N, H, W = 5, 12, 16
SIDES = ("left", "right")
RADIUS = 0.03
#: Each hand's nearest vertex lies this far from the object: in contact (under ARCTIC's
#: 3 mm), never inside it.
GAP = 0.002
#: Evaluation options that keep the tests fast and give the 5-frame contact an MDev window.
FAST = dict(icp_random_starts=0, mdev_min_frames=3)
#: Error metrics: every summary value but the F-scores, the success flag and CDev (which
#: the truth scores as the true contact distances, under 3 mm).
ERRORS = (
    "mpjpe_mm",
    "cd_sq_cm2",
    "cd_cm",
    "cd_h_sq_cm2",
    "cd_h_cm",
    "mdev_mm",
    "pen_mm",
    "acc_h_ms2",
    "acc_o_ms2",
    "mrrpe_ho_mm",
    "rot_err_deg",
    "trans_err_mm",
    "scale_err_pct",
)


def _mesh_vertices():
    import trimesh

    return np.asarray(trimesh.creation.icosphere(subdivisions=1, radius=RADIUS).vertices)


def _truth(identical: bool = False) -> dict[str, formats.HandObjectState]:
    """Both hands touching a ball from either side (left at -x, right at +x) while the
    scene drifts; ``identical``: the left hand's truth is the right hand's arrays."""
    from grag_jax.hand import default_hand, posed_hand

    drift = np.stack([np.zeros(N), 0.004 * np.arange(N) ** 2, 0.01 * np.arange(N)], 1)
    centre = np.array([0.0, 0.0, 0.5])
    ball = _mesh_vertices()
    states = {}
    for side, d in (("left", np.array([1.0, 0, 0])), ("right", np.array([-1.0, 0, 0]))):
        model = default_hand("right" if identical else side)
        pose = np.full((N, 45), 0.1)
        orient = np.tile([0.2, -0.3, 0.1], (N, 1))
        betas = np.zeros(10)
        verts, _ = posed_hand(model, betas, pose[:1], orient[:1])
        # The hand's extreme vertex along d, GAP before the ball's extreme vertex against d.
        v = verts[0, np.argmax(verts[0] @ d)]
        x = centre + ball[np.argmin(ball @ d)]
        transl = (x - GAP * d - v) + drift
        _, joints = posed_hand(model, betas, pose, orient)
        states[side] = formats.HandObjectState(
            object_R=np.tile(np.eye(3), (N, 1, 1)),
            object_t=centre + drift,
            object_scale=1.0,
            hand_pose=pose,
            hand_global_orient=orient,
            hand_transl=transl,
            hand_betas=betas,
            hand_scale=1.0,
            joints3d=joints + transl[:, None],
            contact=np.ones(N),
        )
    if identical:
        states["left"] = states["right"]
    return states


def _write(root, truth, *, init_offset=(0.0, 0.0, 0.0)):
    """A two-hand folder with ``truth`` as its ground truth (and true vertices); its
    initialisation is the truth with the left hand moved by ``init_offset``."""
    import trimesh

    from grag_jax.hand import default_hand, posed_hand

    mesh = root.parent / f"{root.name}_ball.obj"
    trimesh.creation.icosphere(subdivisions=1, radius=RADIUS).export(mesh)
    vertices = {}
    for side, s in truth.items():
        v, _ = posed_hand(default_hand(side), s.hand_betas, s.hand_pose, s.hand_global_orient)
        vertices[side] = v + s.hand_transl[:, None]
    init = {s: dataclasses.replace(t, joints3d=None, contact=None) for s, t in truth.items()}
    init["left"] = dataclasses.replace(
        init["left"], hand_transl=init["left"].hand_transl + init_offset
    )
    meta = formats.SequenceMeta(
        num_frames=N,
        fps=10.0,
        width=W,
        height=H,
        hand_side="right",
        hands=SIDES,
        gt_object_mesh="gt/object_mesh.obj",
    )
    masks = {side: np.zeros((N, H, W), bool) for side in SIDES}
    masks["left"][:, :4, :4] = True
    masks["right"][:, -4:, -4:] = True
    rng = np.random.default_rng(0)
    return formats.write_sequence(
        root,
        meta,
        rgb=rng.integers(0, 255, (N, H, W, 3), dtype=np.uint8),
        object_mask=np.zeros((N, H, W), bool),
        hand_mask=masks,
        depth=np.full((N, H, W), 0.5),
        K=np.tile(np.array([[20.0, 0, W / 2], [0, 20, H / 2], [0, 0, 1]]), (N, 1, 1)),
        R_wc=np.tile(np.eye(3), (N, 1, 1)),
        t_wc=np.zeros((N, 3)),
        joints2d={s: np.zeros((N, 21, 2), np.float32) for s in SIDES},
        joints2d_conf={s: np.ones((N, 21), np.float32) for s in SIDES},
        init=init,
        gaussians=formats.example_gaussians(64, radius=RADIUS),
        contact={s: np.ones(N) for s in SIDES},
        ground_truth=truth,
        gt_hand_vertices=vertices,
        files={"gt/object_mesh.obj": mesh},
    )


def _results(truth, **left_changes):
    """The truth as a result (its object shape the true mesh's vertices), the left hand's
    fields changed as given."""
    points = _mesh_vertices()
    out = {
        side: dataclasses.replace(s, contact=None, object_points=points)
        for side, s in truth.items()
    }
    out["left"] = dataclasses.replace(out["left"], **left_changes)
    return out


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    truth = _truth()
    root = _write(tmp_path_factory.mktemp("bimanual_eval") / "two", truth, init_offset=[0, 0, 0.02])
    return root, truth


@pytest.fixture(scope="module")
def exact(folder):
    root, truth = folder
    return evaluate_hands(_results(truth), root, **FAST)


def test_the_truth_scores_zero_for_both_hands(exact):
    assert set(exact["per_hand"]) == set(SIDES)
    for side in SIDES:
        summary = exact["per_hand"][side]
        for key in ERRORS:
            # Zero up to the float32 the true vertices are stored in.
            assert summary[key] == pytest.approx(0.0, abs=1e-3), (side, key)
        assert summary["success"] == 1.0 and summary["f5_pct"] == pytest.approx(100.0)
        assert 0.0 < summary["cdev_mm"] < 3.0, side
    assert exact["mrrpe_hands_mm"] == pytest.approx(0.0, abs=1e-9)
    assert exact["combined"] is exact["summary"]


def test_moving_the_left_hand_moves_its_mrrpe_and_the_hands_mrrpe(folder, exact):
    root, truth = folder
    d = np.array([0.006, -0.008, 0.0])  # 10 mm
    left = truth["left"]
    moved = evaluate_hands(
        _results(truth, hand_transl=left.hand_transl + d, joints3d=left.joints3d + d),
        root,
        **FAST,
    )
    assert moved["per_hand"]["left"]["mrrpe_ho_mm"] == pytest.approx(10.0, rel=1e-9)
    assert moved["mrrpe_hands_mm"] == pytest.approx(10.0, rel=1e-9)
    assert moved["per_frame"]["mrrpe_hands_mm"] == pytest.approx([10.0] * N, rel=1e-9)
    assert moved["per_hand"]["left"]["mpjpe_mm"] == pytest.approx(0.0, abs=1e-9)
    assert moved["per_hand"]["left"]["cd_h_cm"] > 0.5  # the wrist moved 1 cm off the object
    assert moved["per_hand"]["right"] == exact["per_hand"]["right"]
    # Combined: the mean of the hands for a hand's metric, the object's metrics once.
    combined = moved["combined"]
    for key, value in combined.items():
        if key == "mrrpe_hands_mm":
            continue
        per_hand = [moved["per_hand"][side][key] for side in SIDES]
        if key in OBJECT_METRICS:
            assert value == per_hand[0] == per_hand[1], key
        elif key == "success":
            assert value == min(per_hand)
        else:
            assert value == pytest.approx(np.mean(per_hand), rel=1e-12), key
    assert combined["mrrpe_ho_mm"] == pytest.approx(5.0, rel=1e-9)


def test_each_hand_is_its_view_scored_alone(folder, exact):
    root, truth = folder
    reader = formats.open_sequence(root)
    alone = evaluate_sequence(_results(truth)["left"], reader.hand_view("left"), **FAST)
    assert alone["summary"] == exact["per_hand"]["left"]


def test_identical_ground_truth_of_both_hands_is_scored(tmp_path):
    truth = _truth(identical=True)
    root = _write(tmp_path / "same", truth)
    report = evaluate_hands(_results(truth), root, **FAST)
    assert report["mrrpe_hands_mm"] == 0.0
    for side in SIDES:
        assert report["per_hand"][side]["mpjpe_mm"] == 0.0
        assert report["per_hand"][side]["mrrpe_ho_mm"] == pytest.approx(0.0, abs=1e-9)
    assert all(np.isfinite(report["combined"][k]) for k in ("cd_h_cm", "pen_mm", "acc_h_ms2"))


def test_two_hand_result_round_trip(folder, tmp_path):
    _, truth = folder
    results = _results(truth)
    results = {
        s: dataclasses.replace(r, hand_vertices=np.full((N, 4, 3), i + 1.0))
        for i, (s, r) in enumerate(results.items())
    }
    path = save_result(tmp_path / "run", results)
    stored = np.load(path)
    assert stored["hands"].tolist() == ["left", "right"]
    assert {"object_R", "object_points", "left_joints3d", "right_hand_vertices"} <= set(stored)
    assert "joints3d" not in stored and "left_object_R" not in stored
    back = load_hand_results(tmp_path / "run")
    assert list(back) == list(SIDES)
    for side in SIDES:
        for key in ("object_R", "object_t", "object_points", "hand_transl", "joints3d"):
            np.testing.assert_array_equal(getattr(back[side], key), getattr(results[side], key))
        np.testing.assert_array_equal(back[side].hand_vertices, results[side].hand_vertices)
        single = load_result(path, hand=side)
        np.testing.assert_array_equal(single.hand_pose, results[side].hand_pose)
    with pytest.raises(ValueError, match="a two-hand result .* give hand="):
        load_result(path)


def test_two_hand_result_errors_name_file_and_field(folder, tmp_path):
    _, truth = folder
    results = _results(truth)
    other = dataclasses.replace(results["right"], object_t=results["right"].object_t + 1)
    with pytest.raises(ValueError, match="disagree on the object's 'object_t'"):
        save_result(tmp_path, {"left": results["left"], "right": other})
    with pytest.raises(ValueError, match=r"one state per side \['left', 'right'\]"):
        save_result(tmp_path, {"left": results["left"]})
    arrays = dict(np.load(save_result(tmp_path / "a", results)))
    del arrays["right_joints3d"]
    np.savez(tmp_path / "b.npz", **arrays)
    with pytest.raises(ValueError, match=r"b.npz: missing keys \['right_joints3d'\]"):
        load_hand_results(tmp_path / "b.npz")
    arrays["right_joints3d"] = np.zeros((N, 20, 3))
    np.savez(tmp_path / "c.npz", **arrays)
    with pytest.raises(ValueError, match=r"c.npz: field 'right_joints3d' has shape"):
        load_hand_results(tmp_path / "c.npz")
    arrays["hands"] = np.array(["left", "left"])
    np.savez(tmp_path / "d.npz", **arrays)
    with pytest.raises(ValueError, match=r"d.npz: field 'hands' must be \['left', 'right'\]"):
        load_result(tmp_path / "d.npz", hand="left")
    single = save_result(tmp_path / "single", results["right"])
    with pytest.raises(ValueError, match="a single-hand result .* give side="):
        load_hand_results(single)
    assert list(load_hand_results(single, side="right")) == ["right"]


def test_initialisation_of_both_hands(folder):
    root, truth = folder
    init = results_from_initialisation(root)
    assert list(init) == list(SIDES)
    np.testing.assert_allclose(init["right"].joints3d, truth["right"].joints3d, atol=1e-9)
    np.testing.assert_allclose(init["left"].joints3d, truth["left"].joints3d + [0, 0, 0.02])


def test_cli_scores_both_hands_and_single_hand_results(folder, tmp_path, capsys):
    from grag_jax.cli import main

    root, truth = folder
    out = tmp_path / "init.json"
    assert main(["eval", "init", "--gt", str(root), "--icp-starts", "0", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    for row in ("two (init) [left]", "two (init) [right]", "two (init) [combined]"):
        assert row in text
    assert "MRRPE-LR[mm]" in text
    report = json.loads(out.read_text())["sequences"]["two (init)"]
    assert set(report["per_hand"]) == set(SIDES)
    assert report["per_hand"]["left"]["mrrpe_ho_mm"] == pytest.approx(20.0, rel=1e-6)
    assert report["per_hand"]["right"]["mrrpe_ho_mm"] == pytest.approx(0.0, abs=1e-6)
    assert report["mrrpe_hands_mm"] == pytest.approx(20.0, rel=1e-6)
    assert report["combined"]["mrrpe_hands_mm"] == report["mrrpe_hands_mm"]
    # A two-hand result is scored per hand; a single-hand one for hand_side, said in a line.
    results = _results(truth)
    two = save_result(tmp_path / "two_run", results)
    one = save_result(tmp_path / "one_run", results["right"])
    argv = ["eval", str(two.parent), str(one.parent), "--gt", str(root), str(root)]
    assert main([*argv, "--icp-starts", "0"]) == 0
    text = capsys.readouterr().out
    notes = [line for line in text.splitlines() if line.startswith("note:")]
    assert notes == [
        "note: two #2: a single-hand result for a two-hand sequence: scored for its "
        "hand_side hand 'right'"
    ]
    written = json.loads((tmp_path / "two_run" / "metrics.json").read_text())["sequences"]
    assert written["two"]["mrrpe_hands_mm"] == pytest.approx(0.0, abs=1e-9)
    assert "per_hand" not in written["two #2"]
    assert written["two #2"]["summary"]["mpjpe_mm"] == pytest.approx(0.0, abs=1e-9)
