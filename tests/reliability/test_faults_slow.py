"""Real faults against real `grag-jax track` processes (slow: each run compiles).

Kill -9 during the final write over an earlier run, two runs on one OUT at once, and a full
disk (a small tmpfs, only as root) while meshes are written.
"""

import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from grag_jax.formats import write_example_sequence

pytestmark = pytest.mark.slow

SETS = [
    "window.steps=4",
    "sog.num_object_gaussians=64",
    "sog.max_image_gaussians=64",
    "sog.num_neighbours=8",
]

# Runs the CLI, but SIGKILLs itself at the second rename of the final publication.
_KILL_DURING_PUBLISH = """
import os, signal, sys
real = os.replace
count = [0]
def replace(src, dst):
    if ".staging-" in str(src) and ".staging-" not in str(dst):
        count[0] += 1
        if count[0] == 2:
            os.kill(os.getpid(), signal.SIGKILL)
    return real(src, dst)
os.replace = replace
from grag_jax.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    return write_example_sequence(
        tmp_path_factory.mktemp("faults") / "seq", num_frames=17, width=64, height=48
    )


def _args(seq, out, *extra):
    sets = [a for s in SETS for a in ("--set", s)]
    return ["track", str(seq), "--out", str(out), "--quiet", *sets, *extra]


def _run(args, **kwargs):
    return subprocess.run(
        [sys.executable, "-m", "grag_jax", *args], capture_output=True, text=True, **kwargs
    )


def _leftovers(out):
    return sorted(
        p.relative_to(out).as_posix()
        for p in out.rglob("*")
        if p.name.startswith(".staging-") or ".tmp" in p.name
    )


def test_kill_during_the_final_write_over_an_earlier_run(sequence, tmp_path):
    from grag_jax.evaluation import load_result
    from grag_jax.formats import OutputsIncompleteError, verify_outputs

    out = tmp_path / "out"
    assert _run(_args(sequence, out)).returncode == 0
    other = _args(sequence, out, "--restart", "--set", "weights.sog=2.0")
    killed = subprocess.run(
        [sys.executable, "-c", _KILL_DURING_PUBLISH, *other], capture_output=True, text=True
    )
    assert killed.returncode == -9, killed.stderr
    # Half published: no manifest, so readers refuse the folder instead of mixing runs.
    assert not (out / "outputs.json").exists()
    with pytest.raises(OutputsIncompleteError):
        load_result(out)
    # Without --restart the rerun resumes every window of the killed run and publishes it.
    again = _run(_args(sequence, out, "--set", "weights.sog=2.0"))
    assert again.returncode == 0, again.stderr
    verify_outputs(out)
    assert "sog = 2.0" in (out / "config.toml").read_text()
    assert json.loads((out / "result.json").read_text())["resumed_windows"] == 3
    assert _leftovers(out) == []


def test_a_second_run_on_the_same_out_is_refused(sequence, tmp_path):
    from grag_jax.formats import verify_outputs

    out = tmp_path / "out"
    first = subprocess.Popen(
        [sys.executable, "-m", "grag_jax", *_args(sequence, out, "--set", "window.steps=40")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lock = out / ".grag-jax.lock"
    deadline = time.time() + 300
    while time.time() < deadline and not (lock.is_file() and lock.read_text().strip()):
        time.sleep(0.05)
    second = _run(_args(sequence, out, "--restart", "--set", "weights.sog=2.0"))
    stdout, stderr = first.communicate(timeout=600)
    assert second.returncode == 2, second.stderr
    assert f"pid {first.pid}" in second.stderr and "Traceback" not in second.stderr
    assert first.returncode == 0, stderr
    verify_outputs(out)
    assert "steps = 40" in (out / "config.toml").read_text()


def _mount_tmpfs(path, size):
    return (
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True
        ).returncode
        == 0
    )


@pytest.mark.skipif(os.geteuid() != 0 or shutil.which("mount") is None, reason="needs root")
def test_full_disk_while_writing_meshes(sequence, tmp_path):
    from grag_jax.formats import verify_outputs

    full = tmp_path / "full"
    assert _run(_args(sequence, full, "--meshes", "ply")).returncode == 0
    page = 4096
    pages = lambda files: sum(-(-f.stat().st_size // page) * page for f in files)  # noqa: E731
    meshes = sorted((full / "meshes").iterdir())
    before_meshes = pages(p for p in full.rglob("*") if p.is_file() and p.parent.name != "meshes")
    size = before_meshes + pages(meshes[: len(meshes) // 3]) + 8 * page
    disk = tmp_path / "disk"
    disk.mkdir()
    if not _mount_tmpfs(disk, size):
        pytest.skip("cannot mount a tmpfs here")
    try:
        out = disk / "out"
        failed = _run(_args(sequence, out, "--meshes", "ply"))
        assert failed.returncode == 3, failed.stdout + failed.stderr
        assert "no space left" in failed.stderr and "Traceback" not in failed.stderr
        assert not (out / "outputs.json").exists() and not (out / "result.npz").exists()
        assert _leftovers(out) == []
        subprocess.run(["mount", "-o", f"remount,size={4 * size}", str(disk)], check=True)
        again = _run(_args(sequence, out, "--meshes", "ply"))
        assert again.returncode == 0, again.stderr
        verify_outputs(out)
        assert len(list((out / "meshes").iterdir())) == len(meshes)
        np.testing.assert_array_equal(
            np.load(out / "result.npz")["object_t"], np.load(full / "result.npz")["object_t"]
        )
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)
