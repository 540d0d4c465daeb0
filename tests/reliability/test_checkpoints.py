"""Checkpoints: the fingerprint covers the inputs and names what changed; damage is handled."""

import os

import numpy as np
import pytest

from grag_jax.formats import open_sequence
from grag_jax.tracker import (
    CheckpointError,
    CheckpointMismatchError,
    CheckpointStore,
    input_digests,
)
from grag_jax.tracker._checkpoint import digests_key

ARRAYS = {
    "object_R": np.eye(3)[None].repeat(8, 0),
    "object_t": np.zeros((8, 3)),
    "hand_pose": np.zeros((8, 45)),
    "hand_global_orient": np.zeros((8, 3)),
    "hand_transl": np.zeros((8, 3)),
    "object_scale": np.asarray(1.0),
    "hand_scale": np.asarray(1.0),
    "depth_scale": np.asarray(1.0),
    "loss_history": np.ones(4),
    "start": np.asarray(0),
}


def _store(seq, out, **kwargs):
    digests = input_digests(open_sequence(seq), "config", "sequential")
    return CheckpointStore(out / "checkpoints", digests_key(digests), inputs=digests, **kwargs)


@pytest.mark.parametrize(
    "change, named",
    [
        (lambda s: _rewrite_npz(s / "init.npz", "object_t", 0.01), "init.npz"),
        (lambda s: _rewrite_npz(s / "cameras.npz", "t_wc", 0.01), "cameras.npz"),
        (lambda s: _rewrite_npz(s / "joints2d.npz", "uv", 1.0), "joints2d.npz"),
        (
            lambda s: (s / "contact.json").write_text('{"flags": [1,1,1,1,1,1,1,1,1]}'),
            "contact.json",
        ),
        (lambda s: _touch(s / "rgb" / "000004.png"), "rgb/"),
        (lambda s: _touch(s / "masks" / "object" / "000004.png"), "masks/object/"),
        (lambda s: _touch(s / "depth.npy"), "depth.npy"),
        (lambda s: _append(s / "object" / "gaussians.ply"), "object/gaussians.ply"),
    ],
)
def test_changed_inputs_are_refused_naming_the_input(sequence_copy, tmp_path, change, named):
    _store(sequence_copy, tmp_path).save(0, ARRAYS)
    change(sequence_copy)
    with pytest.raises(CheckpointMismatchError, match=f"{named} changed.*--restart"):
        _store(sequence_copy, tmp_path)


def test_same_inputs_resume(sequence_copy, tmp_path):
    _store(sequence_copy, tmp_path).save(0, ARRAYS)
    back = _store(sequence_copy, tmp_path).load(0)
    np.testing.assert_array_equal(back["object_t"], ARRAYS["object_t"])


def test_corrupt_manifest_truncated_and_foreign_checkpoints(sequence_copy, tmp_path):
    store = _store(sequence_copy, tmp_path)
    store.save(0, ARRAYS)
    store.save(1, {**ARRAYS, "start": np.asarray(7)})
    path = store.path(0)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(CheckpointError, match="window_00000.npz: unreadable checkpoint"):
        store.load(0)
    other = CheckpointStore(tmp_path / "other", "another-run")
    other.save(1, ARRAYS)
    os.replace(other.path(1), store.path(1))  # a checkpoint of another run mixed in
    with pytest.raises(CheckpointMismatchError, match="written by another run"):
        store.load(1)
    (store.folder / "manifest.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="unreadable checkpoint manifest.*--restart"):
        _store(sequence_copy, tmp_path)


def test_restart_deletes_only_what_grag_jax_wrote(sequence_copy, tmp_path):
    store = _store(sequence_copy, tmp_path)
    store.save(0, ARRAYS)
    (store.folder / "my_notes.txt").write_text("keep me")
    (store.folder / ".window_00001.npz.k2j3h.tmp.npz").write_bytes(b"killed write")
    _store(sequence_copy, tmp_path, restart=True)
    assert sorted(p.name for p in store.folder.iterdir()) == ["manifest.json", "my_notes.txt"]


def _rewrite_npz(path, key, delta):
    arrays = dict(np.load(path))
    arrays[key] = arrays[key] + delta
    np.savez(path, **arrays)


def _touch(path):
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))


def _append(path):
    with open(path, "ab") as handle:
        handle.write(b"\0")
