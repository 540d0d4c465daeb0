"""Two-hand import: Dyn-HaMR's two tracks, HOLD's bimanual build, per-hand contact.

Every two-hand result is compared with what the single-hand import gives for each hand on
its own, so a hand of a two-hand folder is exactly that hand's single-hand conversion.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import H, W, write_png
from test_hold import N as HOLD_N
from test_hold import _mano_like_model, _write_hold
from test_import import _import

from grag_jax.adapters import AdapterError, import_hold, read_dynhamr, read_dynhamr_hands
from grag_jax.formats import check_sequence, open_sequence
from grag_jax.hand import default_hand, mirror_hand
from grag_jax.stages import ContactIntervalsError, parse_hand_contact_intervals

STATE_KEYS = ("hand_pose", "hand_global_orient", "hand_transl", "hand_betas", "object_R")


def _left_masks(scene) -> dict:
    """Per-hand mask folders: the scene's hand masks as the right hand's, and a left hand
    below the object (rows 10-24) that is 6 px away in frames 0-1 and touches it after."""
    folder = scene.root / "masks" / "hand_left"
    for i in range(scene.n):
        m = np.zeros((H, W), np.uint8)
        m[(31 if i < 2 else 25) : 34, 22:30] = 255
        write_png(folder / f"{i:04d}.png", m)
    return {"left": folder, "right": scene.paths["hand_masks"]}


@pytest.fixture(scope="module")
def two_hands(shared_scene, tmp_path_factory):
    """The scene imported with both hands, and each hand imported on its own."""
    root = tmp_path_factory.mktemp("bimanual")
    masks = _left_masks(shared_scene)
    both = _import(shared_scene, root / "both", hands="both", hand_masks=masks)
    single = {
        "right": _import(shared_scene, root / "right"),
        "left": _import(
            shared_scene,
            root / "left",
            hand_side="left",
            hand_masks=masks["left"],
            hand_model=default_hand("left"),
        ),
    }
    return both, single


def test_dynhamr_tracks_map_to_their_hands(shared_scene, tmp_path):
    """Each side gets the track its is_right flags name (not the order in the file), and it
    is the track read_dynhamr reads for that side on its own."""
    data = dict(np.load(shared_scene.paths["dynhamr"]))
    swapped = {k: v if k == "intrins" else v[::-1] for k, v in data.items()}
    path = tmp_path / "swapped.npz"
    np.savez(path, **swapped)
    tracks = read_dynhamr_hands(path)
    assert {s: t.track for s, t in tracks.items()} == {"left": 1, "right": 0}
    for side, track in tracks.items():
        alone = read_dynhamr(path, hand_side=side)
        assert track.side == side and track.track == alone.track
        for key in ("pose", "global_orient", "transl", "betas", "K", "R_wc", "t_wc"):
            np.testing.assert_array_equal(getattr(track, key), getattr(alone, key))
    with pytest.raises(AdapterError, match=r"swapped\.npz: the hands .* share one track"):
        read_dynhamr_hands(path, tracks={"left": 0, "right": 0})


def test_two_tracks_import_as_each_hands_single_import(two_hands):
    both, single = two_hands
    report = check_sequence(both)
    assert report.problems == []
    reader = open_sequence(both)
    assert reader.hands == ("left", "right")
    assert reader.meta.hand_side == "right"
    assert reader.meta.source["dynhamr"]["tracks"] == {"left": 0, "right": 1}
    for side in ("left", "right"):
        view, alone = reader.hand_view(side), open_sequence(single[side])
        got, want = view.init(), alone.init()
        for key in STATE_KEYS:
            np.testing.assert_array_equal(getattr(got, key), getattr(want, key), err_msg=key)
        np.testing.assert_array_equal(view.joints2d, alone.joints2d)
        np.testing.assert_array_equal(view.joints2d_conf, alone.joints2d_conf)
    # The two hands are different tracks, not one hand twice.
    assert not np.allclose(reader.hand_view("left").init().hand_transl, reader.init().hand_transl)


def test_mask_proximity_contact_per_hand(two_hands):
    both, single = two_hands
    reader = open_sequence(both)
    # Right hand touches the object in frames 0-1, the left one in frames 2-3.
    np.testing.assert_array_equal(reader.hand_view("right").contact, [1, 1, 0, 0])
    np.testing.assert_array_equal(reader.hand_view("left").contact, [0, 0, 1, 1])
    np.testing.assert_array_equal(
        reader.hand_view("left").contact, open_sequence(single["left"]).contact
    )
    batch = reader.hand_view("left").frames(0, 4)
    assert batch.hand_mask[2, 25, 25] and not batch.hand_mask[0, 25, 25]
    assert batch.other_hand_mask[0, 15, 10]  # the right hand's mask


def test_dynhamr_cameras_per_track(shared_scene, tmp_path):
    """With Dyn-HaMR's cameras, a track stored in another world (its own cameras) is moved
    into the world of the hand_side track's cameras."""
    from scipy.spatial.transform import Rotation

    from grag_jax.adapters import transform_mano
    from grag_jax.hand import rest_joints

    scene, masks = shared_scene, _left_masks(shared_scene)
    data = dict(np.load(scene.paths["dynhamr"]))
    B, b = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix(), np.array([0.1, -0.3, 0.2])
    left = default_hand("left")
    J0 = np.asarray(rest_joints(left, data["betas"][0])[0], np.float64)
    n = scene.n
    orient, transl = transform_mano(
        data["root_orient"][0], data["trans"][0], np.broadcast_to(B, (n, 3, 3)), b, J0
    )
    data["root_orient"] = np.stack([orient, data["root_orient"][1]])
    data["trans"] = np.stack([transl, data["trans"][1]])
    R_other = data["cam_R"][0] @ B.T  # X_cam = R X + t = R B^T (B X + b) + t - R B^T b
    data["cam_R"] = np.stack([R_other, data["cam_R"][1]])
    data["cam_t"] = np.stack(
        [data["cam_t"][0] - np.einsum("tij,j->ti", R_other, b), data["cam_t"][1]]
    )
    np.savez(tmp_path / "worlds.npz", **data)
    out = _import(
        scene,
        tmp_path / "seq",
        hands="both",
        hand_masks=masks,
        dynhamr=tmp_path / "worlds.npz",
        cameras="dynhamr",
        joints2d="none",
    )
    assert check_sequence(out).problems == []
    init = open_sequence(out).hand_view("left").init()
    original = np.load(scene.paths["dynhamr"])
    np.testing.assert_allclose(init.hand_transl, original["trans"][0], atol=1e-9)
    R = Rotation.from_rotvec(init.hand_global_orient).as_matrix()
    R0 = Rotation.from_rotvec(original["root_orient"][0]).as_matrix()
    np.testing.assert_allclose(R, R0, atol=1e-9)


def _bimanual_hold(root):
    """A HOLD build with entities.left added (label 250 in the top-left corner)."""
    build, *_ = _write_hold(root)
    data = np.load(build / "data.npy", allow_pickle=True).item()
    rng = np.random.default_rng(7)
    data["entities"]["left"] = {
        "hand_poses": 0.2 * rng.normal(size=(HOLD_N, 48)),
        "hand_trans": np.tile([-0.05, 0.0, -0.86], (HOLD_N, 1)),
        "mean_shape": 0.3 * rng.normal(size=10),
    }
    np.save(build / "data.npy", data, allow_pickle=True)
    return build, data["entities"]["left"]


def test_hold_bimanual_build(tmp_path):
    build, left = _bimanual_hold(tmp_path)
    right_model = _mano_like_model()
    models = {"right": right_model, "left": mirror_hand(right_model)}
    out = import_hold(tmp_path / "both", build, hands="both", hand_model=models)
    assert check_sequence(out).problems == []
    reader = open_sequence(out)
    assert reader.hands == ("left", "right")
    init = reader.hand_view("left").init()
    expected = left["hand_poses"][:, 3:] + np.asarray(models["left"].hands_mean, np.float64)
    np.testing.assert_allclose(init.hand_pose, expected, atol=1e-12)
    np.testing.assert_array_equal(init.hand_transl, left["hand_trans"])
    # Label 250 is the left hand's mask, 150 the right's.
    batch = reader.hand_view("left").frames(0, HOLD_N)
    assert batch.hand_mask[:, 1, 1].all() and not batch.hand_mask[:, 10, 10].any()
    assert batch.other_hand_mask[:, 10, 10].all() and not batch.other_hand_mask[:, 1, 1].any()
    # The right hand is what the single-hand import gives; the far left hand has no contact.
    alone = open_sequence(import_hold(tmp_path / "right", build, hand_model=right_model))
    for key in STATE_KEYS:
        np.testing.assert_array_equal(getattr(reader.init(), key), getattr(alone.init(), key))
    np.testing.assert_array_equal(reader.contact, alone.contact)
    np.testing.assert_array_equal(reader.hand_view("left").contact, [0, 0, 0])


def test_vlm_contact_per_hand(tmp_path):
    build, _ = _bimanual_hold(tmp_path)
    answer = {
        "left": {"contact_intervals": [{"start_sec": 0.1, "end_sec": 0.2}]},
        "right": {"contact_intervals": [], "no_contact_before_sec": 0.0},
    }
    path = tmp_path / "vlm.txt"
    path.write_text("Here you go:\n```json\n" + json.dumps(answer) + "\n```\n")
    out = import_hold(tmp_path / "seq", build, hands="both", contact=path, joints2d="none")
    assert check_sequence(out).problems == []
    reader = open_sequence(out)
    np.testing.assert_array_equal(reader.hand_view("left").contact, [0, 1, 1])
    np.testing.assert_array_equal(reader.hand_view("right").contact, [0, 0, 0])
    assert reader.meta.source["contact"] == "VLM intervals per hand (vlm.txt)"


def test_per_hand_answer_errors():
    ok = {"contact_intervals": []}
    with pytest.raises(ContactIntervalsError, match=r"^vlm\.json: missing field 'left'"):
        parse_hand_contact_intervals({"right": ok}, source="vlm.json")
    with pytest.raises(ContactIntervalsError, match=r"^vlm\.json: a single-hand answer"):
        parse_hand_contact_intervals(ok, source="vlm.json")
    bad = {"left": ok, "right": {"contact_intervals": [{"start_sec": 2, "end_sec": 1}]}}
    with pytest.raises(ContactIntervalsError, match=r"^vlm\.json \[right\]: contact_intervals"):
        parse_hand_contact_intervals(bad, source="vlm.json")


def test_import_errors_name_the_file_and_field(shared_scene, tmp_path):
    scene, masks = shared_scene, _left_masks(shared_scene)
    data = dict(np.load(scene.paths["dynhamr"]))
    data["is_right"] = np.ones_like(data["is_right"])
    np.savez(tmp_path / "allright.npz", **data)
    with pytest.raises(AdapterError, match=r"allright\.npz: no left-hand track \(field 'is_right'"):
        _import(
            scene,
            tmp_path / "seq",
            hands="both",
            hand_masks=masks,
            dynhamr=tmp_path / "allright.npz",
        )
    with pytest.raises(AdapterError, match=r"^hand_masks: two hands take one folder per hand"):
        _import(scene, tmp_path / "seq", hands="both")
    with pytest.raises(AdapterError, match=r"^dynhamr_track: two hands take one track per hand"):
        _import(scene, tmp_path / "seq", hands="both", hand_masks=masks, dynhamr_track=1)
    build, *_ = _write_hold(tmp_path / "hold")
    with pytest.raises(AdapterError, match=r"data\.npy: missing field 'entities\.left'"):
        import_hold(tmp_path / "seq", build, hands="both")
    assert not (tmp_path / "seq").exists()


def test_cli_two_hands(shared_scene, tmp_path, capsys):
    from grag_jax.cli._main import main

    build, _ = _bimanual_hold(tmp_path)
    out = tmp_path / "seq"
    assert main(["import", "hold", str(out), str(build), "--hands", "both"]) == 0
    assert "imported and valid" in capsys.readouterr().out
    assert open_sequence(out).hands == ("left", "right")
    p = shared_scene.paths
    argv = ["import", "video", str(tmp_path / "v"), "--frames", str(p["frames"])]
    argv += ["--object-masks", str(p["object_masks"]), "--hand-masks", str(p["hand_masks"])]
    argv += ["--dynhamr", str(p["dynhamr"]), "--sam3d-ply", str(p["sam3d_ply"])]
    argv += ["--sam3d-poses", str(p["sam3d_poses"]), "--hands", "both"]
    assert main(argv) == 2
    message = capsys.readouterr().out
    assert message.count("\n") == 1 and "--left-hand-masks" in message
    assert main(argv + ["--left-hand-masks", str(p["hand_masks"])]) == 2
    assert "not both" in capsys.readouterr().out
