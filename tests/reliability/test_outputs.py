"""Outputs: never a non-finite number, valid JSON, published as one unit, nothing mixed."""

import dataclasses
import json
import os

import numpy as np
import pytest
from reliability_helpers import fake_result

from grag_jax.config import GragConfig
from grag_jax.evaluation import load_result
from grag_jax.formats import OutputsIncompleteError, verify_outputs, write_json
from grag_jax.tracker import NonFiniteResultError, _output, publish_outputs


def _strict_json(path):
    """Parse rejecting NaN / Infinity tokens (which Python's json accepts by default)."""

    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(path.read_text(), parse_constant=refuse)


def test_non_finite_result_is_refused_naming_field_frame_and_window(example_sequence, tmp_path):
    result = fake_result(example_sequence)
    t = np.array(result.state.object_t)
    t[8, 1] = np.nan
    bad = dataclasses.replace(result, state=dataclasses.replace(result.state, object_t=t))
    with pytest.raises(NonFiniteResultError, match=r"'object_t'.*frame 8 \(window 1\)"):
        publish_outputs(tmp_path / "out", bad, GragConfig())
    assert not (tmp_path / "out" / "result.npz").exists()
    hist = np.array(result.loss_history)
    hist[1, 2] = np.inf
    bad = dataclasses.replace(result, loss_history=hist)
    with pytest.raises(NonFiniteResultError, match="'loss_history'.*window 1, step 2"):
        publish_outputs(tmp_path / "out", bad, GragConfig())


def test_json_outputs_are_always_valid_json(tmp_path):
    write_json(
        tmp_path / "a.json", {"x": float("nan"), "y": [1.0, float("inf")], "z": np.float32(2)}
    )
    assert _strict_json(tmp_path / "a.json") == {"x": None, "y": [1.0, None], "z": 2.0}


def test_published_outputs_verify_and_load(example_sequence, tmp_path):
    out = tmp_path / "out"
    (out / "checkpoints").mkdir(parents=True)
    publish_outputs(out, fake_result(example_sequence), GragConfig(), run_key="k1")
    manifest = _strict_json(out / "outputs.json")
    assert set(manifest["files"]) == {"result.npz", "result.json", "config.toml"}
    assert manifest["fingerprint"] == "k1"
    _strict_json(out / "result.json")
    verify_outputs(out)
    assert load_result(out).num_frames == 9
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []


def test_interrupted_publication_is_refused_by_readers(example_sequence, tmp_path, monkeypatch):
    out = tmp_path / "out"
    (out / "checkpoints").mkdir(parents=True)
    publish_outputs(out, fake_result(example_sequence), GragConfig(), run_key="old")
    calls = []
    real = os.replace

    def dying_replace(src, dst):  # the process "dies" after the first rename into OUT
        if ".staging-" in str(src) and ".staging-" not in str(dst):
            calls.append(dst)
            if len(calls) > 1:
                raise KeyboardInterrupt
        real(src, dst)

    monkeypatch.setattr(_output.os, "replace", dying_replace)
    new = fake_result(example_sequence, windows=3)
    with pytest.raises(KeyboardInterrupt):
        publish_outputs(out, new, GragConfig(), run_key="new")
    monkeypatch.undo()
    assert not (out / "outputs.json").exists()
    with pytest.raises(OutputsIncompleteError, match="rerun the same"):
        load_result(out)
    # No staging folder or temporary file is left behind.
    assert not [p for p in out.iterdir() if p.name.startswith(".")]
    publish_outputs(out, new, GragConfig(), run_key="new")
    assert load_result(out).num_frames == 9
    assert np.load(out / "result.npz")["loss_history"].shape == (3, 3)


def test_a_modified_output_is_refused(example_sequence, tmp_path):
    out = tmp_path / "out"
    publish_outputs(out, fake_result(example_sequence), GragConfig())
    (out / "result.json").write_text("{}\n")
    with pytest.raises(OutputsIncompleteError, match="does not match"):
        verify_outputs(out)


def test_failed_staging_leaves_the_previous_outputs_intact(example_sequence, tmp_path, monkeypatch):
    """A full disk while staging (here: writing meshes) keeps the earlier, complete outputs."""
    out = tmp_path / "out"
    publish_outputs(out, fake_result(example_sequence), GragConfig(), run_key="old")
    before = (out / "outputs.json").read_bytes()

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device", str(out / "meshes" / "hand_000005.ply"))

    monkeypatch.setattr(_output, "write_meshes", full_disk)
    with pytest.raises(OSError):
        publish_outputs(
            out, fake_result(example_sequence), GragConfig(), meshes={"hand": None}, run_key="new"
        )
    assert (out / "outputs.json").read_bytes() == before
    verify_outputs(out)
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_unpublishing_removes_only_what_grag_jax_wrote(example_sequence, tmp_path):
    out = tmp_path / "out"
    publish_outputs(out, fake_result(example_sequence), GragConfig())
    (out / "meshes").mkdir()
    (out / "meshes" / "hand_000000.ply").write_text("old mesh")
    (out / "meshes" / "notes.txt").write_text("mine")
    (out / "notes.txt").write_text("mine")
    (out / ".result.npz.abc123.tmp.npz").write_bytes(b"left by a killed write")
    _output.remove_outputs(out)
    left = sorted(p.relative_to(out).as_posix() for p in out.rglob("*"))
    assert left == ["meshes", "meshes/notes.txt", "notes.txt"]
