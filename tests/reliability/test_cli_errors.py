"""One error path: anticipated failures are a few lines and a documented exit code."""

import os

import pytest

import grag_jax.tracker
from grag_jax.cli import _main


def _no_traceback(text):
    assert "Traceback" not in text, text
    assert len(text.strip().splitlines()) <= 4, text


def test_out_that_is_a_file(example_sequence, tmp_path, cli):
    (tmp_path / "f").write_text("x")
    code, text = cli("track", example_sequence, "--out", tmp_path / "f", "--quiet")
    assert code == 2 and "exists and is not a folder" in text
    _no_traceback(text)
    code, text = cli("track", example_sequence, "--out", tmp_path / "f" / "sub", "--quiet")
    assert code == 2 and "is a file, not a folder" in text


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_out_not_writable(example_sequence, tmp_path, cli):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        code, text = cli("track", example_sequence, "--out", ro / "o", "--quiet")
    finally:
        ro.chmod(0o700)
    assert code == 2 and "not writable" in text


@pytest.mark.parametrize(
    "args, expect",
    [
        (["--parallel-chunk", "0"], "--parallel-chunk must be at least 1"),
        (["--cpu-devices", "0"], "--cpu-devices must be at least 1"),
        (["--set", "window.nope=3"], "window.nope"),
        (["--config", "missing.toml"], "missing.toml"),
        (["--preset", "quick"], "unknown preset 'quick': expected one of default, fast, fastest"),
        (["--preset", "fast", "--config", "x.toml"], "--preset and --config name two configs"),
        (["--preset", "fast", "--set", "terms.frame_devices=3"], "terms.frame_devices = 3"),
    ],
)
def test_track_usage_errors(example_sequence, tmp_path, cli, args, expect):
    code, text = cli("track", example_sequence, "--out", tmp_path / "o", "--quiet", *args)
    assert code == 2 and expect in text
    _no_traceback(text)


def test_missing_sequence(tmp_path, cli):
    code, text = cli("track", tmp_path / "none", "--out", tmp_path / "o", "--quiet")
    assert code == 2 and "no such folder" in text
    _no_traceback(text)


def test_sigint_exits_130_and_says_the_command_resumes(
    example_sequence, tmp_path, cli, monkeypatch
):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(grag_jax.tracker, "SequenceTracker", interrupted)
    code, text = cli("track", example_sequence, "--out", tmp_path / "o", "--quiet")
    assert code == 130 and "the same command resumes" in text
    _no_traceback(text)


def test_io_errors_are_one_line(example_sequence, tmp_path, cli, monkeypatch):
    def full(*args, **kwargs):
        raise OSError(28, "No space left on device", str(tmp_path / "o" / "result.npz"))

    monkeypatch.setattr(grag_jax.tracker, "SequenceTracker", full)
    code, text = cli("track", example_sequence, "--out", tmp_path / "o", "--quiet")
    assert code == 3 and "no space left" in text and "result.npz" in text
    _no_traceback(text)


def test_locked_out_is_refused_naming_the_holder(example_sequence, tmp_path, cli, monkeypatch):
    def locked(*args, **kwargs):
        raise grag_jax.tracker.OutputLockedError(f"{tmp_path}: in use by another run (pid 42)")

    monkeypatch.setattr(grag_jax.tracker, "SequenceTracker", locked)
    code, text = cli("track", example_sequence, "--out", tmp_path / "o", "--quiet")
    assert code == 2 and "pid 42" in text


def test_a_bug_shows_its_traceback_and_debug_shows_everything(tmp_path, cli, monkeypatch):
    import grag_jax.cli._validate as v

    def bug(args):
        raise ZeroDivisionError("bug")

    monkeypatch.setattr(v, "run", bug)
    code, text = cli("validate", tmp_path)
    assert code == 70 and "Traceback" in text and "bug in grag_jax" in text
    with pytest.raises(ZeroDivisionError):
        _main.main(["--debug", "validate", str(tmp_path)])


@pytest.mark.parametrize(
    "args, expect",
    [
        (["--frames", "0"], "--frames must be at least"),
        (["--frames", "1"], "--frames must be at least"),
        (["--width", "0"], "--width must be at least"),
        (["--object", "no_such_thing"], "not a procedural object"),
        (["--fps", "0"], "--fps must be positive"),
        (["--mask-noise", "-1"], "--mask-noise must be at least 0"),
        (["--occluded-joints", "-2"], "--occluded-joints must be at least 0"),
    ],
)
def test_synth_argument_errors(tmp_path, cli, args, expect):
    code, text = cli("synth", "--out", tmp_path / "s", "--quiet", *args)
    assert code == 2 and expect in text
    _no_traceback(text)


def test_synth_refuses_an_existing_out(tmp_path, cli):
    (tmp_path / "s").mkdir()
    code, text = cli("synth", "--out", tmp_path / "s", "--quiet")
    assert code == 2 and "--overwrite" in text


def test_info_on_a_truncated_ply(sequence_copy, cli):
    ply = sequence_copy / "object" / "gaussians.ply"
    ply.write_bytes(ply.read_bytes()[:-100])
    code, text = cli("info", sequence_copy)
    assert code == 2 and "gaussians.ply" in text
    _no_traceback(text)
