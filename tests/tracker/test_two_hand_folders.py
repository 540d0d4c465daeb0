"""With ``window.hands = "hand_side"`` a two-hand folder is tracked and scored for its
``hand_side`` hand as the same data in a single-hand folder, but for the other hand's mask,
which hides the object from the image terms (both hands: test_two_hand_tracking.py)."""

import dataclasses

import jax
import numpy as np
import pytest

from grag_jax import formats
from grag_jax.config import load_config

TINY = ["window.steps=4", "sog.num_object_gaussians=64", "sog.max_image_gaussians=64"]


def _with_joints(state, side):
    """``state`` with its hand's world joints (the procedural hand of ``side``)."""
    from grag_jax.hand import default_hand, posed_hand

    _, joints = posed_hand(
        default_hand(side), state.hand_betas, state.hand_pose, state.hand_global_orient
    )
    joints3d = state.hand_scale * np.asarray(joints) + state.hand_transl[:, None]
    return dataclasses.replace(state, joints3d=joints3d, contact=np.zeros(len(joints3d)))


def _rewrite(source, root, mesh, *, two_hands):
    """``source``'s data as a new folder with ground truth (its initialisation moved), one
    hand or two (the left one elsewhere in the image, with its own joints, state, contact)."""
    reader = formats.open_sequence(source)
    n = reader.num_frames
    batch = reader.frames(0, n)
    init = reader.init()
    truth = dataclasses.replace(
        init,
        object_t=init.object_t + [0.01, -0.005, 0.02],
        hand_transl=init.hand_transl + [0.0, 0.01, -0.01],
        hand_pose=init.hand_pose + 0.1,
    )
    right = {
        "hand_mask": batch.hand_mask,
        "joints2d": batch.joints2d,
        "joints2d_conf": batch.joints2d_conf,
        "init": init,
        "ground_truth": _with_joints(truth, "right"),
        "contact": reader.contact,
    }
    if two_hands:
        left_mask = np.zeros_like(batch.hand_mask)
        left_mask[:, -8:, :6] = True
        moved = dict(hand_transl=init.hand_transl - [0.1, 0.0, 0.0])
        left = {
            "hand_mask": left_mask & ~batch.object_mask,
            "joints2d": batch.joints2d + np.float32(-20.0),
            "joints2d_conf": batch.joints2d_conf * np.float32(0.5),
            "init": dataclasses.replace(init, **moved),
            "ground_truth": _with_joints(dataclasses.replace(truth, **moved), "left"),
            "contact": np.zeros(n),
        }
        per_hand = {k: {"left": left[k], "right": right[k]} for k in right}
        meta = dataclasses.replace(reader.meta, hands=("left", "right"), hand_side="right")
    else:
        per_hand, meta = right, reader.meta
    meta = dataclasses.replace(meta, gt_object_mesh="gt/object_mesh.obj")
    return formats.write_sequence(
        root,
        meta,
        rgb=batch.rgb,
        object_mask=batch.object_mask,
        depth=batch.depth,
        K=reader.K,
        R_wc=reader.R_wc,
        t_wc=reader.t_wc,
        gaussians=formats.read_gaussian_ply(reader.gaussians_path),
        files={"gt/object_mesh.obj": mesh},
        **per_hand,
    )


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    base = tmp_path_factory.mktemp("two_hand_folders")
    import trimesh

    source = formats.write_example_sequence(base / "example", num_frames=9, width=64, height=48)
    mesh = base / "sphere.obj"  # the example's object: a ball of radius 5 cm
    trimesh.creation.icosphere(subdivisions=2, radius=0.05).export(mesh)
    return {
        "single": _rewrite(source, base / "single", mesh, two_hands=False),
        "two": _rewrite(source, base / "two", mesh, two_hands=True),
    }


def _window_tasks(seq, config):
    from grag_jax.tracker import SequenceTracker

    tracker = SequenceTracker(seq, None, config, mode="parallel")
    try:
        return [tracker.task(k, from_init=True) for k in range(tracker.num_windows)]
    finally:
        tracker.close()


def test_a_two_hand_folder_gives_the_tracker_its_hand_sides_windows(folders):
    import equinox as eqx

    assert formats.check_sequence(folders["two"]).problems == []
    config = load_config(overrides=[*TINY, 'window.hands="hand_side"'])
    single, two = (_window_tasks(folders[n], config) for n in ("single", "two"))
    assert len(single) == len(two) == 2
    for a, b in zip(single, two, strict=True):
        # The other hand is an occluder of the object (the visibility gate sees both masks):
        # the tracked hand's mask and more.
        occ_a, occ_b = np.asarray(a.data.occluder_mask), np.asarray(b.data.occluder_mask)
        assert np.all(occ_b[occ_a]) and occ_b.sum() > occ_a.sum()
        b = eqx.tree_at(lambda t: t.data.occluder_mask, b, a.data.occluder_mask)
        # Every other input of the window solve (data, initial variables, asset, shape,
        # bounds) is the single-hand folder's.
        leaves_a, tree_a = jax.tree_util.tree_flatten(a)
        leaves_b, tree_b = jax.tree_util.tree_flatten(b)
        assert tree_a == tree_b
        for x, y in zip(leaves_a, leaves_b, strict=True):
            # Equal up to the last bit of float32 distance transforms, which differ by that
            # between two reads of the same folder too.
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=0, atol=1e-5)
    # The left hand is there and differs: the view of it reads its own data.
    left = formats.open_sequence(folders["two"]).hand_view("left")
    right = formats.open_sequence(folders["two"])
    assert not np.array_equal(left.init().hand_transl, right.init().hand_transl)
    assert not np.array_equal(left.frames(0, 1).hand_mask, right.frames(0, 1).hand_mask)


def test_a_two_hand_folder_is_scored_for_its_hand_side(folders):
    from grag_jax.evaluation import evaluate_sequence, result_from_initialisation

    scores = {
        n: evaluate_sequence(result_from_initialisation(s), s, icp_random_starts=0)["summary"]
        for n, s in folders.items()
    }
    assert scores["single"]["mpjpe_mm"] > 1.0  # the initialisation is off the truth
    for key in ("mpjpe_mm", "cd_h_sq_cm2", "trans_err_mm", "rot_err_deg"):
        assert scores["two"][key] == pytest.approx(scores["single"][key], rel=1e-9), key
