"""Two-hand synthetic sequences (``hands="both"``): format, geometry, contact per scenario, the
per-hand errors, the command line, and that single-hand generation is unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from grag_jax.formats import check_sequence, open_sequence
from grag_jax.synth import (
    CONTACT_THRESHOLD,
    SCENARIOS,
    MeshSDF,
    SynthConfig,
    generate_sequence,
    load_textured_mesh,
    mesh_distance,
)

FRAMES = 10
OBJECTS = {"handover": "printed_box", "carry": "bottle", "twist": "printed_box"}


@pytest.fixture(scope="module")
def sequences(tmp_path_factory):
    """One small two-hand sequence per scenario (medium noise), generated on first use."""
    root = tmp_path_factory.mktemp("bimanual")
    made = {}

    def get(scenario: str):
        if scenario not in made:
            cfg = SynthConfig(
                object=OBJECTS[scenario],
                num_frames=FRAMES,
                width=128,
                height=96,
                seed=0,
                noise="medium",
                num_gaussians=300,
                hands="both",
                scenario=scenario,
            )
            made[scenario] = generate_sequence(cfg, root / scenario)
        return made[scenario]

    return get


def _truth(seq):
    """Per hand (reader view, ground truth, vertices) and the object's SDF at true size."""
    rd = open_sequence(seq)
    mesh = load_textured_mesh(rd.gt_mesh_path, texture_size=None)
    hands = {}
    for side in rd.hands:
        view = rd.hand_view(side)
        hands[side] = (view, view.ground_truth(), view.gt_hand_vertices())
    return rd, MeshSDF(mesh.vertices, mesh.faces), hands


def _object_distance(sdf, gt, verts):
    """Signed distance [T, V] of world hand vertices to the true object surface (the true
    mesh is the asset at gt.object_scale, so the pose without the scale maps onto it)."""
    return sdf(np.einsum("tji,tvj->tvi", gt.object_R, verts - gt.object_t[:, None]))


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_two_hand_sequence_is_valid_with_both_hands_visible(sequences, scenario):
    seq = sequences(scenario)
    assert check_sequence(seq).problems == []
    rd = open_sequence(seq)
    assert rd.hands == ("left", "right") and rd.meta.hand_side == "right"
    assert rd.meta.source["scenario"] == scenario
    fb = rd.frames(0, rd.num_frames)
    other = rd.hand_view("left").frames(0, rd.num_frames).hand_mask
    for mask in (fb.hand_mask, other):
        assert np.mean(mask.sum(axis=(1, 2)) > 0) >= 0.8
    # One label per pixel: the hands' and the object's masks never overlap.
    assert not np.any(fb.hand_mask & other) and not np.any(fb.object_mask & other)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_hands_do_not_enter_the_object_or_each_other(sequences, scenario):
    from grag_jax.hand import default_hand

    rd, sdf, hands = _truth(sequences(scenario))
    for _, gt, verts in hands.values():
        assert _object_distance(sdf, gt, verts).min() > -3e-3
    (_, _, left), (_, _, right) = hands["left"], hands["right"]
    gap = mesh_distance(left, default_hand("left").faces, right, default_hand("right").faces)
    assert gap.min() > 5e-3
    np.testing.assert_allclose(gap, rd.meta.source["gt_min_hand_hand_distance_m"], atol=1e-5)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_contact_per_hand_follows_the_scenario_and_the_distances(sequences, scenario):
    rd, sdf, hands = _truth(sequences(scenario))
    contact = {}
    for side, (view, gt, verts) in hands.items():
        # The single-hand rule on each hand: some vertex within 5 mm of the surface.
        min_d = _object_distance(sdf, gt, verts).min(axis=1)
        clear = np.abs(min_d - CONTACT_THRESHOLD) > 1e-4
        np.testing.assert_array_equal(gt.contact[clear], (min_d < CONTACT_THRESHOLD)[clear])
        contact[side] = gt.contact.astype(bool)
        # Flag noise per hand at the medium level (6 % of the frames, rounded).
        assert np.sum(view.contact != gt.contact) == round(0.06 * FRAMES)
    left, right = contact["left"], contact["right"]
    if scenario == "handover":
        assert right[0] and not left[0] and left[-1] and not right[-1]
        assert np.any(left & right)
    elif scenario == "carry":
        assert left.all() and right.all()
    else:
        assert left.all() and not right[0] and not right[-1] and right[FRAMES // 2]


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_each_hands_joints_project_onto_its_own_mask(sequences, scenario):
    seq = sequences(scenario)
    rd, _, hands = _truth(seq)
    obs = np.load(seq / "gt" / "observations.npz")
    masks = {side: view.frames(0, rd.num_frames).hand_mask for side, (view, _, _) in hands.items()}
    for side, (view, gt, _) in hands.items():
        xc = np.einsum("tij,tkj->tki", rd.R_wc, gt.joints3d) + rd.t_wc[:, None]
        uv = xc[..., :2] / xc[..., 2:] * rd.K[:, None, [0, 1], [0, 1]] + rd.K[:, None, :2, 2]
        np.testing.assert_allclose(obs[f"{side}_joints2d"], uv, atol=1e-3)
        # The detector noise is that hand's own: medium level, a few pixels.
        err = np.linalg.norm(view.joints2d - uv, axis=-1)[view.joints2d_conf > 0]
        assert 1.0 < np.median(err) < 8.0
        px = np.round(uv).astype(int)
        t = np.repeat(np.arange(rd.num_frames), 21)
        u, v = px[..., 0].ravel(), px[..., 1].ravel()
        inside = (u >= 0) & (u < rd.meta.width) & (v >= 0) & (v < rd.meta.height)
        t, u, v = t[inside], u[inside], v[inside]
        other = "left" if side == "right" else "right"
        # Inside the hand's silhouette unless the object or the other hand hides them.
        assert masks[side][t, v, u].mean() > 0.6
        assert masks[other][t, v, u].mean() < 0.05


def test_each_hand_gets_its_own_initialisation_errors(sequences):
    rd, _, hands = _truth(sequences("carry"))
    errors = {}
    for side, (view, gt, _) in hands.items():
        init = view.init()
        errors[side] = init.hand_transl - gt.hand_transl
        assert 1e-3 < np.abs(errors[side]).max() < 0.1
        assert np.abs(init.hand_betas - gt.hand_betas).max() > 0.05
    # Independent draws: the two hands' translation errors differ.
    assert np.abs(errors["left"] - errors["right"]).max() > 1e-3


def test_twist_turns_the_object_in_the_holding_hand(sequences):
    from scipy.spatial.transform import Rotation

    rd, _, hands = _truth(sequences("twist"))

    def turn_deg(gt):
        """Angle (deg) of the hand's rotation relative to the object, from frame 0, per frame."""
        rel = np.einsum(
            "tji,tjk->tik", gt.object_R, Rotation.from_rotvec(gt.hand_global_orient).as_matrix()
        )
        return np.degrees(
            (Rotation.from_matrix(rel[:1]).inv() * Rotation.from_matrix(rel)).magnitude()
        )

    left, right = turn_deg(hands["left"][1]), turn_deg(hands["right"][1])
    # The object turns 70 degrees in the left hand's grip; the right hand turns with it.
    assert left[-1] == pytest.approx(70.0, abs=1.0)
    held = np.asarray(rd.meta.source["phase"]["right"]) == 2
    assert held.sum() >= 2 and np.ptp(right[held]) < 0.5


#: Sums of what a single-hand sequence holds, computed with the generator before two-hand
#: support existed (same config as `test_single_hand_generation_is_unchanged`): a change of
#: the single-hand random stream or geometry moves them far beyond the tolerance.
SINGLE_HAND_REFERENCE = {
    "rgb": 13017296.0,
    "depth": 33346.675894,
    "joints2d": 6606.445025,
    # 89.514362 before joints outside the image went undetected (the random stream and
    # every other array unchanged).
    "conf": 87.686398,
    "init_object_t": 3.18863,
    "init_object_R": -7.31333,
    "init_hand_pose": 3.959323,
    "init_hand_transl": 1.177178,
    "init_hand_betas": 0.431739,
    "gt_hand_vertices": 1526.158803,
    "gt_object_t": 2.725188,
    "object_mask": 1622,
    "hand_mask": 3335,
    "contact": [0, 0, 1, 1, 0],
    "init_object_scale": 1.386143105,
}


def test_single_hand_generation_is_unchanged(tmp_path):
    cfg = SynthConfig(
        object="printed_box",
        num_frames=5,
        width=96,
        height=72,
        seed=1,
        noise="medium",
        occlusion="heavy",
        num_gaussians=300,
    )
    # hands="right" is the same config as leaving it unset, and writes the same meta.json.
    assert SynthConfig(**{**cfg.__dict__, "hands": "right"}) == cfg
    assert "hands" not in cfg.to_json() and "scenario" not in cfg.to_json()
    rd = open_sequence(generate_sequence(cfg, tmp_path / "seq"))
    assert rd.meta.hands is None
    fb = rd.frames(0, rd.num_frames)
    init, gt = rd.init(), rd.ground_truth()
    arrays = {
        "rgb": fb.rgb,
        "depth": fb.depth,
        "joints2d": rd.joints2d,
        "conf": rd.joints2d_conf,
        "init_object_t": init.object_t,
        "init_object_R": init.object_R,
        "init_hand_pose": init.hand_pose,
        "init_hand_transl": init.hand_transl,
        "init_hand_betas": init.hand_betas,
        "gt_hand_vertices": rd.gt_hand_vertices(),
        "gt_object_t": gt.object_t,
    }
    got = {k: float(np.sum(np.asarray(v, np.float64))) for k, v in arrays.items()}
    got["object_mask"], got["hand_mask"] = int(fb.object_mask.sum()), int(fb.hand_mask.sum())
    got["contact"] = [int(c) for c in rd.contact]
    got["init_object_scale"] = float(init.object_scale)
    for key, want in SINGLE_HAND_REFERENCE.items():
        assert got[key] == pytest.approx(want, rel=1e-6, abs=2e-6), key


def test_config_refuses_a_scenario_without_two_hands_and_unknown_names():
    with pytest.raises(ValueError, match="needs hands='both'"):
        SynthConfig(scenario="carry")
    with pytest.raises(ValueError, match="scenario 'spin'"):
        SynthConfig(hands="both", scenario="spin")
    with pytest.raises(ValueError, match="hands 'three'"):
        SynthConfig(hands="three")
    assert SynthConfig(hands="both").scenario == "handover"
    assert SynthConfig(hands="left").hand_side == "left"


def test_cli_two_hands_and_its_errors(tmp_path, capsys):
    from grag_jax.cli._main import build_parser, main

    small = ["--frames", "4", "--width", "64", "--height", "48", "--quiet"]
    rc = main(["synth", "--scenario", "twist", "--out", str(tmp_path / "a"), *small])
    assert rc != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: --scenario twist needs --hands both, got --hands right"]
    rc = main(["synth", "--hand", "left", "--scenario", "carry", "--out", str(tmp_path / "b")])
    assert rc != 0 and "needs --hands both" in capsys.readouterr().err
    seq, png = tmp_path / "seq", tmp_path / "m.png"
    rc = main(
        [
            "synth",
            "--hands",
            "both",
            "--scenario",
            "carry",
            "--out",
            str(seq),
            "--noise",
            "light",
            "--montage",
            str(png),
            *small,
        ]
    )
    assert rc == 0 and png.is_file() and "valid" in capsys.readouterr().out
    rd = open_sequence(seq)
    assert rd.hands == ("left", "right") and rd.meta.source["config"]["scenario"] == "carry"
    # The command line offers exactly the generator's scenarios.
    sub = build_parser()._subparsers._group_actions[0].choices["synth"]
    (action,) = [a for a in sub._actions if a.dest == "scenario"]
    assert tuple(action.choices) == SCENARIOS


@pytest.mark.slow  # a YCB scan's two grasps and frames (about 30 s each on a laptop CPU)
@pytest.mark.assets
@pytest.mark.parametrize(
    ("name", "scenario"), [("006_mustard_bottle", "twist"), ("003_cracker_box", "handover")]
)
def test_ycb_two_hand_sequences(shared_assets, tmp_path, name, scenario):
    from grag_jax.hand import default_hand
    from grag_jax.synth import ycb_object_ids

    if name not in ycb_object_ids():
        pytest.skip(f"YCB scan {name} not available (optional shared assets)")
    cfg = SynthConfig(
        object=name,
        num_frames=8,
        width=96,
        height=72,
        num_gaussians=300,
        hands="both",
        scenario=scenario,
    )
    seq = generate_sequence(cfg, tmp_path / "seq")
    assert check_sequence(seq).problems == []
    _, sdf, hands = _truth(seq)
    for _, gt, verts in hands.values():
        assert _object_distance(sdf, gt, verts).min() > -3e-3
    (_, _, left), (_, _, right) = hands["left"], hands["right"]
    faces = default_hand("left").faces, default_hand("right").faces
    assert mesh_distance(left, faces[0], right, faces[1]).min() > 5e-3
