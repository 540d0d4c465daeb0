"""The sequence format: round trip, lazy windows, and one reported problem per kind of damage."""

import json
import shutil

import numpy as np
import pytest

from grag_jax import formats
from grag_jax.cli import main


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    return formats.write_example_sequence(tmp_path_factory.mktemp("seq") / "example", num_frames=10)


@pytest.fixture
def sequence(pristine, tmp_path):
    target = tmp_path / "seq"
    shutil.copytree(pristine, target)
    return target


def test_example_is_valid_and_reads_back(sequence):
    assert formats.validate_sequence(sequence) == []
    reader = formats.open_sequence(sequence)
    assert reader.num_frames == 10
    batch = reader.frames(8, 8)  # clipped at the end
    assert batch.indices.tolist() == [8, 9]
    assert batch.rgb.shape == (2, 48, 64, 3) and batch.rgb.dtype == np.uint8
    assert batch.object_mask.dtype == bool and batch.object_mask.any()
    assert batch.depth.shape == (2, 48, 64)
    np.testing.assert_allclose(batch.K[0, 2], [0, 0, 1])
    init = reader.init()
    assert init.hand_pose.shape == (10, 45) and init.object_scale == 1.0
    assert reader.ground_truth() is None
    assert main(["validate", str(sequence)]) == 0


def test_window_starts_cover_every_frame_with_one_overlap():
    for n in [1, 7, 8, 9, 15, 16, 100]:
        starts = formats.window_starts(n, 8, 7)
        covered = set()
        for s in starts:
            covered |= set(range(s, min(s + 8, n)))
        assert covered == set(range(n))
        assert all(b - a == 7 for a, b in zip(starts, starts[1:], strict=False))
        # Every window after the first contributes at least one frame of its own.
        assert all(s + 1 < n for s in starts[1:])
    assert formats.window_starts(100, 8, 7)[-1] == 98


def test_labels_masks_round_trip(tmp_path):
    root = tmp_path / "labels"
    meta = formats.SequenceMeta(num_frames=2, fps=10.0, width=8, height=6, mask_kind="labels")
    obj = np.zeros((2, 6, 8), bool)
    obj[:, 1:3, 1:4] = True
    hand = np.zeros((2, 6, 8), bool)
    hand[:, 4:, 5:] = True
    state = formats.HandObjectState(
        np.tile(np.eye(3), (2, 1, 1)),
        np.zeros((2, 3)),
        1.0,
        np.zeros((2, 45)),
        np.zeros((2, 3)),
        np.zeros((2, 3)),
        np.zeros(10),
        1.0,
    )
    formats.write_sequence(
        root,
        meta,
        rgb=np.zeros((2, 6, 8, 3), np.uint8),
        object_mask=obj,
        hand_mask=hand,
        depth=np.ones((2, 6, 8)),
        K=np.tile(np.array([[10.0, 0, 4], [0, 10, 3], [0, 0, 1]]), (2, 1, 1)),
        R_wc=np.tile(np.eye(3), (2, 1, 1)),
        t_wc=np.zeros((2, 3)),
        joints2d=np.zeros((2, 21, 2)),
        joints2d_conf=np.zeros((2, 21)),
        init=state,
        gaussians=formats.example_gaussians(8),
        contact_intervals={"contact_intervals": [{"start_sec": 0.05, "end_sec": 1.0}]},
    )
    assert formats.validate_sequence(root) == []
    reader = formats.open_sequence(root)
    batch = reader.frames(0, 2)
    np.testing.assert_array_equal(batch.object_mask, obj)
    np.testing.assert_array_equal(batch.hand_mask, hand)
    # Frame 0 is at t = 0 s, before the interval; frame 1 at 0.1 s is inside.
    assert reader.contact.tolist() == [0.0, 1.0]


def test_writer_is_atomic_on_failure(tmp_path):
    root = tmp_path / "broken"
    meta = formats.SequenceMeta(num_frames=2, fps=10.0, width=8, height=6)
    with pytest.raises(RuntimeError):
        with formats.SequenceWriter(root, meta) as writer:
            writer.write_frame(
                0,
                np.zeros((6, 8, 3), np.uint8),
                np.zeros((6, 8), bool),
                np.zeros((6, 8), bool),
                np.ones((6, 8)),
            )
            raise RuntimeError("interrupted")
    assert not root.exists()
    assert not (tmp_path / "broken.partial").exists()
    with pytest.raises(ValueError, match="never written"):
        with formats.SequenceWriter(root, meta):
            pass
    assert not root.exists()


def _rewrite_npz(path, **changes):
    arrays = formats.read_npz(path)
    arrays.update(changes)
    for key, value in list(arrays.items()):
        if value is None:
            del arrays[key]
    formats.write_npz(path, arrays)


def _break_missing_rgb(root):
    (root / "rgb" / "000003.png").unlink()


def _break_nonbinary_mask(root):
    mask = np.full((48, 64), 128, np.uint8)
    formats.write_png(root / "masks/object/000002.png", mask)


def _break_mask_shape(root):
    formats.write_png(root / "masks/hand/000001.png", np.zeros((10, 10), np.uint8))


def _break_camera_count(root):
    arrays = formats.read_npz(root / "cameras.npz")
    _rewrite_npz(root / "cameras.npz", K=arrays["K"][:5])


def _break_intrinsics(root):
    arrays = formats.read_npz(root / "cameras.npz")
    K = arrays["K"].copy()
    K[4, 0, 0] = -1.0
    _rewrite_npz(root / "cameras.npz", K=K)


def _break_rotation(root):
    arrays = formats.read_npz(root / "init.npz")
    R = arrays["object_R"].copy()
    R[2] *= 2.0
    _rewrite_npz(root / "init.npz", object_R=R)


def _break_nonfinite_translation(root):
    arrays = formats.read_npz(root / "init.npz")
    t = arrays["hand_transl"].copy()
    t[1, 2] = np.nan
    _rewrite_npz(root / "init.npz", hand_transl=t)


def _break_depth_nan(root):
    depth = np.load(root / "depth.npy")
    depth[3, 0, 0] = np.inf
    np.save(root / "depth.npy", depth)


def _break_depth_shape(root):
    np.save(root / "depth.npy", np.ones((10, 48, 60), np.float32))


def _break_joint_dtype(root):
    arrays = formats.read_npz(root / "joints2d.npz")
    _rewrite_npz(root / "joints2d.npz", uv=arrays["uv"].astype(np.int32))


def _break_confidence_range(root):
    _rewrite_npz(root / "joints2d.npz", conf=np.full((10, 21), 2.0))


def _break_contact(root):
    (root / "contact.json").write_text(json.dumps({"flags": [0, 1, 1]}))


def _break_contact_intervals(root):
    (root / "contact.json").write_text(json.dumps({"contact_intervals": [{"start_sec": 3}]}))


def _break_missing_key(root):
    _rewrite_npz(root / "init.npz", hand_betas=None)


def _break_scale(root):
    _rewrite_npz(root / "init.npz", object_scale=np.array(-1.0))


def _break_gaussians(root):
    (root / "object/gaussians.ply").write_bytes(
        b"ply\nformat binary_little_endian 1.0\nend_header\n"
    )


def _break_missing_file(root):
    (root / "joints2d.npz").unlink()


def _break_meta(root):
    meta = json.loads((root / "meta.json").read_text())
    meta["fps"] = -3
    (root / "meta.json").write_text(json.dumps(meta))


BREAKAGES = {
    "missing rgb frame": (_break_missing_rgb, "rgb/", "missing frame"),
    "non-binary mask": (_break_nonbinary_mask, "masks/object/000002.png", "not binary"),
    "mask of wrong size": (
        _break_mask_shape,
        "masks/hand/000001.png",
        "expected an image of shape",
    ),
    "camera count": (_break_camera_count, "cameras.npz: K", "expected shape (10, 3, 3)"),
    "invalid intrinsics": (_break_intrinsics, "cameras.npz: K", "invalid intrinsic"),
    "not a rotation": (_break_rotation, "init.npz: object_R", "not rotations"),
    "non-finite": (_break_nonfinite_translation, "init.npz: hand_transl", "non-finite"),
    "depth non-finite": (_break_depth_nan, "depth.npy", "non-finite"),
    "depth shape": (_break_depth_shape, "depth.npy", "expected shape (10, 48, 64)"),
    "joint dtype": (_break_joint_dtype, "joints2d.npz: uv", "floating-point"),
    "confidence range": (_break_confidence_range, "joints2d.npz: conf", "[0, 1]"),
    "contact count": (_break_contact, "contact.json", "10 entries"),
    "contact schema": (_break_contact_intervals, "contact.json", "end_sec"),
    "missing key": (_break_missing_key, "init.npz: hand_betas", "missing array"),
    "bad scale": (_break_scale, "init.npz: object_scale", "positive"),
    "bad gaussians": (_break_gaussians, "object/gaussians.ply", ""),
    "missing file": (_break_missing_file, "joints2d.npz", "missing file"),
    "bad meta": (_break_meta, "meta.json", "fps"),
}


@pytest.mark.parametrize("name", sorted(BREAKAGES))
def test_each_kind_of_damage_is_reported_once_by_file_and_field(sequence, name, capsys):
    breaker, where, what = BREAKAGES[name]
    breaker(sequence)
    problems = [str(p) for p in formats.validate_sequence(sequence)]
    assert len(problems) == 1, problems
    assert problems[0].startswith(where), problems
    assert what in problems[0], problems
    assert main(["validate", str(sequence)]) == 1
    out = capsys.readouterr().out
    assert "INVALID, 1 problem(s)" in out and where in out


def test_several_problems_reported_at_once(sequence):
    _break_missing_rgb(sequence)
    _break_intrinsics(sequence)
    _break_contact(sequence)
    problems = formats.validate_sequence(sequence)
    assert len(problems) == 3
    with pytest.raises(formats.SequenceInvalidError, match="3 problem"):
        formats.require_valid(sequence)


def test_not_a_sequence(tmp_path):
    problems = formats.validate_sequence(tmp_path)
    assert len(problems) == 1 and "meta.json" in str(problems[0])
    assert main(["validate", str(tmp_path / "nope")]) == 1
