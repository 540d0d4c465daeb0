"""Two-hand sequence folders (format version 1 with ``meta.json: hands``): written, read back
hand by hand, validated field by field; single-hand folders exactly as before."""

import dataclasses
import filecmp
import json
import shutil

import numpy as np
import pytest

from grag_jax import formats
from grag_jax.cli import main

N, H, W = 3, 12, 16
SIDES = ("left", "right")
OBJECT_KEYS = ["object_R", "object_t", "object_scale"]
HAND_KEYS = ["hand_pose", "hand_global_orient", "hand_transl", "hand_betas", "hand_scale"]


def _state(rng, object_t, *, ground_truth=False):
    """A state with its own hand and the given (shared) object translation."""
    return formats.HandObjectState(
        object_R=np.tile(np.eye(3), (N, 1, 1)),
        object_t=object_t,
        object_scale=1.1,
        hand_pose=rng.normal(size=(N, 45)),
        hand_global_orient=rng.normal(size=(N, 3)),
        hand_transl=rng.normal(size=(N, 3)),
        hand_betas=rng.normal(size=10),
        hand_scale=rng.uniform(0.9, 1.1),
        joints3d=rng.normal(size=(N, 21, 3)) if ground_truth else None,
        contact=rng.integers(0, 2, N).astype(np.float32) if ground_truth else None,
    )


def _data(seed=0):
    """Per-frame arrays with disjoint object, left-hand and right-hand regions."""
    rng = np.random.default_rng(seed)
    obj = np.zeros((N, H, W), bool)
    obj[:, 2:6, 2:7] = True
    hands = {side: np.zeros((N, H, W), bool) for side in SIDES}
    for i in range(N):
        hands["left"][i, 7:11, i : i + 4] = True
        hands["right"][i, 1:5, 9 + i : 13 + i] = True
    object_t = rng.normal(size=(N, 3))
    return {
        "rng": rng,
        "object_mask": obj,
        "hand_mask": hands,
        "joints2d": {s: rng.uniform(0, W, (N, 21, 2)).astype(np.float32) for s in SIDES},
        "joints2d_conf": {s: rng.uniform(0.1, 1, (N, 21)).astype(np.float32) for s in SIDES},
        "init": {s: _state(rng, object_t) for s in SIDES},
        "ground_truth": {s: _state(rng, object_t, ground_truth=True) for s in SIDES},
        "gt_hand_vertices": {s: rng.normal(size=(N, 7, 3)).astype(np.float32) for s in SIDES},
    }


def _write(root, data, *, mask_kind="binary", hands=SIDES, hand_side="right", **extra):
    """A folder from ``data`` (its per-hand values as given: mappings or plain arrays)."""
    meta = formats.SequenceMeta(
        num_frames=N,
        fps=10.0,
        width=W,
        height=H,
        hand_side=hand_side,
        mask_kind=mask_kind,
        hands=hands,
    )
    arrays = {k: v for k, v in data.items() if k != "rng"}
    arrays.update(extra)
    arrays.setdefault(
        "contact",
        {"left": np.array([0.0, 1.0, 1.0])},
    )
    arrays.setdefault(
        "contact_intervals",
        {"right": {"contact_intervals": [{"start_sec": 0.15, "end_sec": 1.0}]}},
    )
    rng = np.random.default_rng(1)
    return formats.write_sequence(
        root,
        meta,
        rgb=rng.integers(0, 255, (N, H, W, 3), dtype=np.uint8),
        depth=rng.uniform(0.3, 1.0, (N, H, W)),
        K=np.tile(np.array([[20.0, 0, W / 2], [0, 20, H / 2], [0, 0, 1]]), (N, 1, 1)),
        R_wc=np.tile(np.eye(3), (N, 1, 1)),
        t_wc=np.zeros((N, 3)),
        gaussians=formats.example_gaussians(8),
        **arrays,
    )


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    base = tmp_path_factory.mktemp("bimanual")
    data = _data()
    return {kind: _write(base / kind, data, mask_kind=kind) for kind in ("binary", "labels")}


@pytest.fixture
def two_hands(pristine, tmp_path):
    target = tmp_path / "two"
    shutil.copytree(pristine["binary"], target)
    return target


def _assert_state_is(read, written):
    for key in ("object_R", "object_t", "hand_pose", "hand_global_orient", "hand_transl"):
        np.testing.assert_array_equal(getattr(read, key), getattr(written, key), err_msg=key)
    np.testing.assert_array_equal(read.hand_betas, written.hand_betas)
    assert read.object_scale == written.object_scale
    assert read.hand_scale == written.hand_scale
    for key in ("joints3d", "contact"):
        if getattr(written, key) is None:
            assert getattr(read, key) is None
        else:
            np.testing.assert_array_equal(getattr(read, key), getattr(written, key))


@pytest.mark.parametrize("mask_kind", ["binary", "labels"])
def test_each_hand_reads_back_exactly(pristine, mask_kind):
    data = _data()
    root = pristine[mask_kind]
    assert formats.validate_sequence(root) == []
    reader = formats.open_sequence(root)
    assert reader.hands == ("left", "right") and reader.meta.two_hands
    assert reader.meta.hand_side == "right"  # the hand a single-hand consumer gets
    contact = {"left": [0.0, 1.0, 1.0], "right": [0.0, 0.0, 1.0]}  # frame 2 at 0.2 s
    for side, view in (("right", reader), ("left", reader.hand_view("left"))):
        other = "left" if side == "right" else "right"
        assert view.meta.hand_side == side and view.hands == ("left", "right")
        batch = view.frames(0, N)
        np.testing.assert_array_equal(batch.object_mask, data["object_mask"])
        np.testing.assert_array_equal(batch.hand_mask, data["hand_mask"][side])
        np.testing.assert_array_equal(batch.other_hand_mask, data["hand_mask"][other])
        np.testing.assert_array_equal(batch.joints2d, data["joints2d"][side])
        np.testing.assert_array_equal(batch.joints2d_conf, data["joints2d_conf"][side])
        assert view.contact.tolist() == contact[side] == batch.contact.tolist()
        assert formats.contact_flags(root, reader.meta, hand=side).tolist() == contact[side]
        _assert_state_is(view.init(), data["init"][side])
        _assert_state_is(view.ground_truth(), data["ground_truth"][side])
        np.testing.assert_array_equal(
            view.gt_hand_vertices(1, 2), data["gt_hand_vertices"][side][1:]
        )
    # The view shares the frames: the right hand's reader is unchanged by taking a view.
    np.testing.assert_array_equal(reader.joints2d, data["joints2d"]["right"])


def test_two_hand_files_on_disk(pristine):
    root = pristine["binary"]
    meta = json.loads((root / "meta.json").read_text())
    keys = list(meta)
    assert meta["hands"] == ["left", "right"]
    assert keys.index("hands") == keys.index("hand_side") + 1
    assert (root / "masks/hand_left/000002.png").is_file()
    assert (root / "masks/hand_right/000002.png").is_file()
    assert not (root / "masks/hand").exists()
    assert sorted(formats.read_npz(root / "joints2d.npz")) == [
        "left_conf",
        "left_uv",
        "right_conf",
        "right_uv",
    ]
    init = formats.read_npz(root / "init.npz")
    assert sorted(init) == sorted(OBJECT_KEYS + [f"{s}_{k}" for s in SIDES for k in HAND_KEYS])
    gt = formats.read_npz(root / "gt/gt.npz")
    gt_hand = HAND_KEYS + ["joints3d", "contact"]
    assert sorted(gt) == sorted(OBJECT_KEYS + [f"{s}_{k}" for s in SIDES for k in gt_hand])
    assert (root / "gt/hand_vertices_left.npy").is_file()
    assert (root / "gt/hand_vertices_right.npy").is_file()
    assert not (root / "gt/hand_vertices.npy").exists()
    contact = json.loads((root / "contact.json").read_text())
    assert contact == {
        "hands": {
            "left": {"flags": [0.0, 1.0, 1.0]},
            "right": {"contact_intervals": [{"start_sec": 0.15, "end_sec": 1.0}]},
        }
    }


def test_label_image_separates_150_and_250(pristine, tmp_path):
    data = _data()
    root = pristine["labels"]
    assert not (root / "masks").exists()
    labels = formats.read_image(root / "labels/000001.png", color=None)
    assert (labels[data["hand_mask"]["left"][1]] == 250).all()
    assert (labels[data["hand_mask"]["right"][1]] == 150).all()
    assert (labels[data["object_mask"][1]] == 50).all()
    # A label image written by another tool: each hand's mask is exactly its label's pixels.
    copy = tmp_path / "labels"
    shutil.copytree(root, copy)
    image = np.zeros((H, W), np.uint8)
    image[0, :5], image[1, :7], image[2, :3] = 150, 250, 50
    formats.write_png(copy / "labels/000000.png", image)
    batch = formats.open_sequence(copy).frames(0, 1)
    assert batch.hand_mask[0].sum() == 5 and batch.hand_mask[0, 0, :5].all()
    assert batch.other_hand_mask[0].sum() == 7 and batch.other_hand_mask[0, 1, :7].all()
    assert batch.object_mask[0].sum() == 3
    left = formats.open_sequence(copy).hand_view("left").frames(0, 1)
    np.testing.assert_array_equal(left.hand_mask, batch.other_hand_mask)


def _single_hand(root, *, per_hand_mappings=False, hands=None):
    """A right-hand folder; with ``per_hand_mappings`` every hand value as {"right": ...}."""
    data = _data(seed=3)
    one = {
        "hand_mask": data["hand_mask"]["right"],
        "joints2d": data["joints2d"]["right"],
        "joints2d_conf": data["joints2d_conf"]["right"],
        "init": data["init"]["right"],
        "ground_truth": data["ground_truth"]["right"],
        "gt_hand_vertices": data["gt_hand_vertices"]["right"],
        "contact": np.array([0.0, 1.0, 1.0]),
        "contact_intervals": None,
    }
    if per_hand_mappings:
        one = {k: v if v is None else {"right": v} for k, v in one.items()}
    return _write(root, {"object_mask": data["object_mask"]}, hands=hands, **one)


def test_single_hand_folder_is_written_and_read_as_before(tmp_path):
    root = _single_hand(tmp_path / "one")
    files = sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())
    frames = [f"{d}/{i:06d}.png" for d in ("masks/hand", "masks/object", "rgb") for i in range(N)]
    assert files == sorted(
        [
            "cameras.npz",
            "contact.json",
            "depth.npy",
            "gt/gt.npz",
            "gt/hand_vertices.npy",
            "init.npz",
            "joints2d.npz",
            "meta.json",
            "object/gaussians.ply",
            *frames,
        ]
    )
    meta = json.loads((root / "meta.json").read_text())
    assert "hands" not in meta
    assert list(meta) == [
        "format",
        "version",
        "num_frames",
        "fps",
        "width",
        "height",
        "hand_side",
        "depth_kind",
        "mask_kind",
        "rgb_suffix",
        "hand_model",
        "object_mesh",
        "gt_object_mesh",
        "source",
    ]
    assert json.loads((root / "contact.json").read_text()) == {"flags": [0.0, 1.0, 1.0]}
    assert list(formats.read_npz(root / "joints2d.npz")) == ["uv", "conf"]
    assert list(formats.read_npz(root / "init.npz")) == OBJECT_KEYS + HAND_KEYS
    reader = formats.open_sequence(root)
    assert reader.hands == ("right",) and not reader.meta.two_hands
    assert reader.frames(0, N).other_hand_mask is None
    with pytest.raises(formats.FormatError, match="field 'hands' is \\['right'\\]"):
        reader.hand_view("left")
    # The per-hand form of the writer, {"right": ...}, writes the very same files.
    again = _single_hand(tmp_path / "again", per_hand_mappings=True)
    cmp = filecmp.dircmp(root, again)
    assert not cmp.left_only and not cmp.right_only
    for name in ("meta.json", "contact.json", "depth.npy", "masks/hand/000001.png"):
        assert filecmp.cmp(root / name, again / name, shallow=False), name
    for name in ("joints2d.npz", "init.npz", "gt/gt.npz"):
        a, b = formats.read_npz(root / name), formats.read_npz(again / name)
        assert list(a) == list(b) and all(np.array_equal(a[k], b[k]) for k in a), name


def test_an_explicit_single_hand_list_reads_as_a_single_hand_folder(tmp_path):
    root = _single_hand(tmp_path / "one", hands=["right"])
    assert json.loads((root / "meta.json").read_text())["hands"] == ["right"]
    assert (root / "masks/hand/000000.png").is_file()
    assert formats.validate_sequence(root) == []
    assert formats.open_sequence(root).hands == ("right",)


@pytest.mark.parametrize(
    ("hands", "hand_side", "what"),
    [
        (["middle"], "right", "unknown side(s) ['middle']"),
        (["left", "left"], "left", "['left'] listed more than once"),
        ([], "right", "no hand listed"),
        ("right", "right", "must be a list"),
        (["left"], "right", "one hand 'left' but hand_side is 'right'"),
        (["right", "right", "up"], "right", "unknown side(s) ['up']; ['right'] listed more"),
    ],
)
def test_bad_hands_lists_are_named(two_hands, hands, hand_side, what, capsys):
    meta = json.loads((two_hands / "meta.json").read_text())
    meta.update(hands=hands, hand_side=hand_side)
    (two_hands / "meta.json").write_text(json.dumps(meta))
    problems = [str(p) for p in formats.validate_sequence(two_hands)]
    assert len(problems) == 1 and problems[0].startswith("meta.json: field 'hands'"), problems
    assert what in problems[0], problems
    assert main(["validate", str(two_hands)]) == 1
    assert "meta.json: field 'hands'" in capsys.readouterr().out
    with pytest.raises(ValueError, match="field 'hands'"):
        formats.SequenceMeta(
            num_frames=1, fps=1, width=1, height=1, hand_side=hand_side, hands=hands
        )


def test_hands_are_stored_sorted(two_hands):
    meta = json.loads((two_hands / "meta.json").read_text())
    meta["hands"] = ["right", "left"]
    (two_hands / "meta.json").write_text(json.dumps(meta))
    assert formats.validate_sequence(two_hands) == []
    read = formats.read_meta(two_hands)
    assert read.hands == ("left", "right")
    assert read.to_json()["hands"] == ["left", "right"]


def _npz_set(path, key, value):
    arrays = formats.read_npz(path)
    if value is None:
        del arrays[key]
    else:
        arrays[key] = value
    formats.write_npz(path, arrays)


def _contact_set(root, update):
    path = root / "contact.json"
    data = json.loads(path.read_text())
    update(data["hands"])
    path.write_text(json.dumps(data))


BREAKAGES = {
    "missing left mask frame": (
        lambda r: (r / "masks/hand_left/000001.png").unlink(),
        "masks/hand_left/",
        "",
        "1 missing frame(s), first 000001.png",
    ),
    "missing right mask folder": (
        lambda r: shutil.rmtree(r / "masks/hand_right"),
        "masks/hand_right/",
        "",
        "missing folder",
    ),
    "non-binary right mask": (
        lambda r: formats.write_png(
            r / "masks/hand_right/000002.png", np.full((H, W), 7, np.uint8)
        ),
        "masks/hand_right/000002.png",
        "",
        "not binary",
    ),
    "missing left_uv": (
        lambda r: _npz_set(r / "joints2d.npz", "left_uv", None),
        "joints2d.npz",
        "left_uv",
        "missing array (expected shape (3, 21, 2))",
    ),
    "right_conf out of range": (
        lambda r: _npz_set(r / "joints2d.npz", "right_conf", np.full((N, 21), 2.0)),
        "joints2d.npz",
        "right_conf",
        "[0, 1]",
    ),
    "left_hand_pose shape": (
        lambda r: _npz_set(r / "init.npz", "left_hand_pose", np.zeros((N, 44))),
        "init.npz",
        "left_hand_pose",
        "expected shape (3, 45)",
    ),
    "right_hand_scale negative": (
        lambda r: _npz_set(r / "init.npz", "right_hand_scale", np.array(-1.0)),
        "init.npz",
        "right_hand_scale",
        "positive",
    ),
    "right_hand_transl non-finite": (
        lambda r: _npz_set(r / "init.npz", "right_hand_transl", np.full((N, 3), np.nan)),
        "init.npz",
        "right_hand_transl",
        "non-finite",
    ),
    "left_hand_betas float16": (
        lambda r: _npz_set(r / "init.npz", "left_hand_betas", np.zeros(10, np.float16)),
        "init.npz",
        "left_hand_betas",
        "float16",
    ),
    "gt left_joints3d shape": (
        lambda r: _npz_set(r / "gt/gt.npz", "left_joints3d", np.zeros((N, 20, 3))),
        "gt/gt.npz",
        "left_joints3d",
        "expected shape (3, 21, 3)",
    ),
    "gt right_contact shape": (
        lambda r: _npz_set(r / "gt/gt.npz", "right_contact", np.zeros(N + 1)),
        "gt/gt.npz",
        "right_contact",
        "expected shape (3), got (4,)",
    ),
    "left hand vertices shape": (
        lambda r: np.save(r / "gt/hand_vertices_left.npy", np.zeros((N, 7, 2), np.float32)),
        "gt/hand_vertices_left.npy",
        "",
        "expected shape (3, V, 3)",
    ),
    "left contact missing": (
        lambda r: _contact_set(r, lambda h: h.pop("left")),
        "contact.json",
        "",
        "field 'hands.left' missing",
    ),
    "left contact count": (
        lambda r: _contact_set(r, lambda h: h.update(left={"flags": [1, 0]})),
        "contact.json",
        "",
        "field 'hands.left.flags' must have 3 entries",
    ),
    "right contact not 0/1": (
        lambda r: _contact_set(r, lambda h: h.update(right={"flags": [0, 0.5, 1]})),
        "contact.json",
        "hands.right.flags",
        "expected 0 or 1",
    ),
    "right contact schema": (
        lambda r: _contact_set(r, lambda h: h.update(right={"contact_intervals": [{"x": 1}]})),
        "contact.json",
        "",
        "hands.right: contact_intervals[0] must be an object with start_sec and end_sec",
    ),
    "unknown hand in contact": (
        lambda r: _contact_set(r, lambda h: h.update(middle={"flags": [0, 0, 0]})),
        "contact.json",
        "hands",
        "unknown hand(s) ['middle']",
    ),
}


@pytest.mark.parametrize("name", sorted(BREAKAGES))
def test_each_two_hand_problem_is_named_by_file_and_field(two_hands, name, capsys):
    """One problem per fault, its file and field (array key, JSON path) as the Problem's."""
    breaker, file, field, what = BREAKAGES[name]
    breaker(two_hands)
    (problem, *others) = formats.validate_sequence(two_hands)
    assert not others, others
    assert (problem.file, problem.field) == (file, field) and what in problem.message, problem
    assert main(["validate", str(two_hands)]) == 1
    out = capsys.readouterr().out
    assert "INVALID, 1 problem(s)" in out and f"{two_hands}/{problem}" in out


def test_every_two_hand_problem_is_reported_at_once(two_hands):
    for name in ("missing left mask frame", "right_hand_scale negative", "left contact count"):
        BREAKAGES[name][0](two_hands)
    _contact_set(two_hands, lambda h: h.pop("right"))
    problems = [str(p) for p in formats.validate_sequence(two_hands)]
    assert len(problems) == 4, problems
    assert any("hands.left.flags" in p for p in problems)
    assert any("'hands.right' missing" in p for p in problems)


@pytest.mark.parametrize(
    ("mask_kind", "where"), [("binary", "masks/hand_left/"), ("labels", "labels/")]
)
def test_a_hand_with_no_pixels_is_warned_per_hand(pristine, tmp_path, mask_kind, where):
    root = tmp_path / mask_kind
    shutil.copytree(pristine[mask_kind], root)
    for i in range(N):
        name = f"{where}{i:06d}.png"
        image = formats.read_image(root / name, color=None)
        image[image == (255 if mask_kind == "binary" else 250)] = 0
        formats.write_png(root / name, image)
    report = formats.check_sequence(root)
    assert report.problems == []
    warnings = [str(w) for w in report.warnings]
    assert len(warnings) == 1 and warnings[0].startswith(where), warnings
    assert "no left hand pixels in any frame" in warnings[0]


def test_single_hand_keys_left_in_a_two_hand_folder_are_warned(two_hands):
    _npz_set(two_hands / "joints2d.npz", "uv", np.zeros((N, 21, 2), np.float32))
    np.save(two_hands / "gt/hand_vertices.npy", np.zeros((N, 7, 3), np.float32))
    report = formats.check_sequence(two_hands)
    assert report.problems == []
    warnings = sorted(str(w) for w in report.warnings)
    assert len(warnings) == 2, warnings
    assert warnings[0].startswith("gt/hand_vertices.npy: ignored in a two-hand folder")
    assert warnings[1].startswith("joints2d.npz: uv: ignored in a two-hand folder")
    assert "'left_uv' and 'right_uv'" in warnings[1]


def test_the_writer_refuses_values_that_are_not_per_hand(tmp_path):
    data = _data()
    with pytest.raises(ValueError, match="hand_mask: a two-hand folder takes one value per hand"):
        _write(tmp_path / "a", data, hand_mask=data["hand_mask"]["left"])
    with pytest.raises(ValueError, match=r"uv: expected one value per hand \['left', 'right'\]"):
        _write(tmp_path / "b", data, joints2d={"left": data["joints2d"]["left"]})
    other = dataclasses.replace(data["init"]["left"], object_scale=2.0)
    with pytest.raises(ValueError, match="disagree on the shared array 'object_scale'"):
        _write(tmp_path / "c", data, init={"left": other, "right": data["init"]["right"]})
    with pytest.raises(ValueError, match="contact of hand right: give exactly one"):
        _write(tmp_path / "d", data, contact_intervals=None)
    assert not any(tmp_path.iterdir())  # nothing half-written


def test_online_replay_reads_the_tracked_hands_masks(pristine):
    from grag_jax.online import sequence_frames

    data = _data()
    frames = list(sequence_frames(pristine["binary"]))
    assert len(frames) == N
    for i, frame in enumerate(frames):
        np.testing.assert_array_equal(frame.hand_mask, data["hand_mask"]["right"][i])


@pytest.mark.parametrize("side", SIDES)
def test_a_changed_mask_of_either_hand_changes_the_runs_inputs(two_hands, side):
    # Resuming checks every input's digest: a new mask of the hand that is not tracked still
    # changes what the tracker reads (the object's visibility gate will see both hands).
    import os

    from grag_jax.tracker import input_digests

    before = input_digests(formats.open_sequence(two_hands), "config", "sequential")
    frame = two_hands / "masks" / f"hand_{side}" / "000001.png"
    os.utime(frame, ns=(frame.stat().st_atime_ns, frame.stat().st_mtime_ns + 10**9))
    after = input_digests(formats.open_sequence(two_hands), "config", "sequential")
    changed = sorted(k for k in before if before[k] != after[k])
    assert changed == [f"masks/hand_{side}/"]
