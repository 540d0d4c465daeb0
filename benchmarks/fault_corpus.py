"""Run a corpus of broken inputs and faults against the real command line and count outcomes.

Each case prepares a sequence or an output folder (a copy of a small valid one, then broken),
runs ``python -m grag_jax ...`` in a fresh process with a time limit, and classifies what
happened:

- ``clear error``: a failure was expected, the exit code is the documented one, the message
  is at most a few lines and names what the case broke, and no traceback was shown;
- ``correct``: the command was expected to succeed (or to recover) and its outputs check out;
- ``traceback``: a Python traceback was printed;
- ``silent``: exit 0 (or the wrong exit code / message) where an error was expected, or an
  expected success whose outputs are wrong;
- ``hang``: the time limit was reached.

After every case each output folder is scanned: a ``.npz`` or ``.json`` holding NaN or
infinity turns the outcome into ``silent`` (an output that lies).

    python benchmarks/fault_corpus.py [--json results.json] [--only SUBSTRING] [--keep DIR]

Tracking cases share a persistent JAX compilation cache, so only the first run compiles.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SETS = ["window.steps=4", "sog.num_object_gaussians=64", "sog.max_image_gaussians=64",
        "sog.num_neighbours=8"]  # fmt: skip
SET_ARGS = [a for s in SETS for a in ("--set", s)]


@dataclass
class Case:
    name: str
    #: (work dir, sequence copy, gt sequence copy) -> argv after ``grag-jax``
    argv: Callable[[Path, Path, Path], list[str]]
    #: what is done to the copies first
    setup: Callable[[Path, Path, Path], None] = lambda w, s, g: None
    #: expected exit code (0: success)
    code: int = 2
    #: text the output must contain (case-insensitive)
    says: tuple[str, ...] = ()
    #: extra check of a success: (work, seq, gt, stdout+stderr) -> problem or None
    check: Callable[[Path, Path, Path, str], str | None] | None = None
    timeout: float = 120.0
    #: run this instead of ``python -m grag_jax`` (a fault injector); gets the argv
    runner: str | None = None
    #: signal sent after the lock file shows the run started: (signal, delay s)
    interrupt: tuple[int, float] | None = None
    tags: list[str] = field(default_factory=list)


# -- helpers that break things ---------------------------------------------------------------
def npz_set(path: Path, key: str, fn) -> None:
    arrays = dict(np.load(path))
    arrays[key] = fn(arrays[key])
    np.savez(path, **arrays)


def meta_set(seq: Path, **changes) -> None:
    meta = json.loads((seq / "meta.json").read_text())
    for k, v in changes.items():
        if v is None:
            meta.pop(k, None)
        else:
            meta[k] = v
    (seq / "meta.json").write_text(json.dumps(meta))


def fifo(path: Path) -> None:
    path.unlink(missing_ok=True)
    os.mkfifo(path)


def truncate(path: Path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def ply_edit(seq: Path, **columns) -> None:
    from grag_jax.formats import GaussianCloud, read_gaussian_ply, write_gaussian_ply

    path = seq / "object" / "gaussians.ply"
    c = read_gaussian_ply(path)
    fields = dict(means=c.means, colors=c.colors, opacities=c.opacities, scales=c.scales,
                  rotations=c.rotations)  # fmt: skip
    for k, fn in columns.items():
        fields[k] = fn(np.asarray(fields[k], np.float64))
    write_gaussian_ply(path, GaussianCloud(**fields))


def few_gaussians(seq: Path, n: int) -> None:
    from grag_jax.formats import example_gaussians, write_gaussian_ply

    write_gaussian_ply(seq / "object" / "gaussians.ply", example_gaussians(n))


def blank(folder: Path) -> None:
    import cv2

    for png in folder.glob("*.png"):
        image = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(png), np.zeros_like(image))


def grey_mask(path: Path, value: int = 7) -> None:
    """Overwrite a mask PNG with one grey level (neither 0 nor 255: not a binary mask)."""
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(path), np.full(image.shape[:2], value, np.uint8))


def touch(path: Path) -> None:
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))


def track(seq: Path, out: Path, *extra: str) -> list[str]:
    return ["track", str(seq), "--out", str(out), "--quiet", *SET_ARGS, *extra]


def tracked(work: Path, seq: Path) -> Path:
    """A finished run of ``seq`` into ``work/out`` (made once per case that needs it)."""
    out = work / "out"
    proc = run_cli(track(seq, out), timeout=900)
    if proc.returncode != 0:
        raise RuntimeError(f"setup run failed: {proc.stdout}{proc.stderr}")
    return out


def outputs_ok(work: Path, seq: Path, gt: Path, text: str) -> str | None:
    from grag_jax.formats import verify_outputs

    try:
        verify_outputs(work / "out")
    except Exception as err:  # noqa: BLE001 - any failure is the finding
        return str(err)
    left = [p.name for p in (work / "out").rglob("*") if ".tmp" in p.name or "staging" in p.name]
    return f"leftover temporary files {left}" if left else None


def nothing_new_in(folder_of: Callable[[Path, Path, Path], Path]):
    def check(work, seq, gt, text):
        folder = folder_of(work, seq, gt)
        new = [p.name for p in folder.iterdir() if p.name.startswith("metrics")]
        return f"wrote {new} into the sequence" if new else None

    return check


_ENV: dict[str, str] = {}


def run_cli(argv: list[str], *, timeout: float = 120.0, runner: str | None = None):
    cmd = (
        [sys.executable, "-c", runner, *argv]
        if runner
        else [sys.executable, "-m", "grag_jax", *argv]
    )
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=_ENV)


_KILL_IN_PUBLISH = """
import os, signal, sys
real = os.replace
n = [0]
def replace(src, dst):
    if ".staging-" in str(src) and ".staging-" not in str(dst):
        n[0] += 1
        if n[0] == 2:
            os.kill(os.getpid(), signal.SIGKILL)
    return real(src, dst)
os.replace = replace
from grag_jax.cli import main
sys.exit(main(sys.argv[1:]))
"""

_HOLD_LOCK = """
import sys, time
from grag_jax.tracker import OutputLock
OutputLock.acquire(sys.argv[1])
print("held", flush=True)
time.sleep(600)
"""

_FULL_DISK = """
import errno, os, sys
import grag_jax.tracker._output as out
def full(folder, *a, **k):
    path = str(folder / "meshes" / "hand_000005.ply")
    raise OSError(errno.ENOSPC, "No space left on device", path)
out.write_meshes = full
from grag_jax.cli import main
sys.exit(main(sys.argv[1:]))
"""


def cases() -> list[Case]:
    S = lambda f: lambda w, s, g: f(s)  # noqa: E731 - setup on the sequence copy
    V = lambda w, s, g: ["validate", str(s)]  # noqa: E731
    c: list[Case] = []
    add = c.append
    # -- validate: the folder and meta.json
    add(
        Case(
            "validate: missing folder",
            lambda w, s, g: ["validate", str(w / "nope")],
            code=1,
            says=("no such folder",),
        )
    )
    add(
        Case(
            "validate: SEQ is a file",
            lambda w, s, g: ["validate", str(s / "meta.json")],
            code=1,
            says=("not a folder",),
        )
    )
    add(
        Case(
            "validate: meta.json missing",
            V,
            S(lambda s: (s / "meta.json").unlink()),
            1,
            ("meta.json",),
        )
    )
    add(
        Case(
            "validate: meta.json not JSON",
            V,
            S(lambda s: (s / "meta.json").write_text("{")),
            1,
            ("meta.json", "json"),
        )
    )
    add(
        Case(
            "validate: meta.json a named pipe",
            V,
            S(lambda s: fifo(s / "meta.json")),
            1,
            ("not a regular file",),
        )
    )
    add(Case("validate: meta version 7", V, S(lambda s: meta_set(s, version=7)), 1, ("version",)))
    add(
        Case(
            "validate: num_frames 0", V, S(lambda s: meta_set(s, num_frames=0)), 1, ("num_frames",)
        )
    )
    add(
        Case(
            "validate: unknown meta field",
            V,
            S(lambda s: meta_set(s, colour="red")),
            1,
            ("unknown",),
        )
    )
    add(
        Case(
            "validate: missing rgb frame",
            V,
            S(lambda s: (s / "rgb/000003.png").unlink()),
            1,
            ("rgb/", "missing"),
        )
    )
    add(
        Case(
            "validate: rgb frame a pipe",
            V,
            S(lambda s: fifo(s / "rgb/000003.png")),
            1,
            ("000003.png", "not a regular file"),
        )
    )
    add(
        Case(
            "validate: non-binary mask",
            V,
            S(lambda s: grey_mask(s / "masks/object/000002.png")),
            1,
            ("not binary",),
        )
    )
    add(
        Case(
            "validate: float16 depth",
            V,
            S(lambda s: np.save(s / "depth.npy", np.load(s / "depth.npy").astype(np.float16))),
            1,
            ("depth.npy", "float16"),
        )
    )
    add(
        Case(
            "validate: NaN depth",
            V,
            S(lambda s: _depth(s, lambda d: d * np.nan)),
            1,
            ("depth.npy", "non-finite"),
        )
    )
    add(
        Case(
            "validate: negative depth",
            V,
            S(lambda s: _depth(s, lambda d: -d - 1)),
            1,
            ("negative",),
        )
    )
    add(
        Case(
            "validate: truncated depth",
            V,
            S(lambda s: truncate(s / "depth.npy")),
            1,
            ("depth.npy",),
        )
    )
    add(
        Case(
            "validate: cameras without R_wc",
            V,
            S(lambda s: _drop(s / "cameras.npz", "R_wc")),
            1,
            ("cameras.npz", "R_wc"),
        )
    )
    add(
        Case(
            "validate: negative focal",
            V,
            S(
                lambda s: npz_set(
                    s / "cameras.npz", "K", lambda k: k * np.array([-1, 1, 1])[:, None]
                )
            ),
            1,
            ("cameras.npz", "K"),
        )
    )
    add(
        Case(
            "validate: R_wc not a rotation",
            V,
            S(lambda s: npz_set(s / "cameras.npz", "R_wc", lambda r: r * 2)),
            1,
            ("R_wc",),
        )
    )
    add(
        Case(
            "validate: truncated cameras.npz",
            V,
            S(lambda s: truncate(s / "cameras.npz")),
            1,
            ("cameras.npz",),
        )
    )
    add(
        Case(
            "validate: joint confidence 2",
            V,
            S(lambda s: npz_set(s / "joints2d.npz", "conf", lambda x: x + 2)),
            1,
            ("conf",),
        )
    )
    add(
        Case(
            "validate: float16 joints",
            V,
            S(lambda s: npz_set(s / "joints2d.npz", "uv", lambda x: x.astype(np.float16))),
            1,
            ("uv", "float16"),
        )
    )
    add(
        Case(
            "validate: contact flags too few",
            V,
            S(lambda s: (s / "contact.json").write_text('{"flags": [0, 1]}')),
            1,
            ("contact",),
        )
    )
    add(
        Case(
            "validate: contact.json not JSON",
            V,
            S(lambda s: (s / "contact.json").write_text("yes")),
            1,
            ("contact.json",),
        )
    )
    add(
        Case(
            "validate: init.npz missing",
            V,
            S(lambda s: (s / "init.npz").unlink()),
            1,
            ("init.npz", "missing"),
        )
    )
    add(
        Case(
            "validate: init.npz a pipe",
            V,
            S(lambda s: fifo(s / "init.npz")),
            1,
            ("init.npz", "not a regular file"),
        )
    )
    add(
        Case(
            "validate: NaN in init",
            V,
            S(lambda s: npz_set(s / "init.npz", "object_t", lambda x: x * np.nan)),
            1,
            ("object_t", "non-finite"),
        )
    )
    add(
        Case(
            "validate: negative object_scale",
            V,
            S(lambda s: npz_set(s / "init.npz", "object_scale", lambda x: -x)),
            1,
            ("object_scale",),
        )
    )
    add(
        Case(
            "validate: 1 Gaussian",
            V,
            S(lambda s: few_gaussians(s, 1)),
            1,
            ("gaussians.ply", "at least"),
        )
    )
    add(
        Case(
            "validate: 3 Gaussians",
            V,
            S(lambda s: few_gaussians(s, 3)),
            1,
            ("gaussians.ply", "at least"),
        )
    )
    add(
        Case(
            "validate: log-scales of 100",
            V,
            S(lambda s: ply_edit(s, scales=lambda x: x * 0 + np.exp(100.0))),
            1,
            ("scale_0..2",),
        )
    )
    add(
        Case(
            "validate: opacity logit beyond float32",
            V,
            S(lambda s: _ascii_opacity(s, "200")),
            1,
            ("opacity",),
        )
    )
    add(
        Case(
            "validate: truncated PLY",
            V,
            S(lambda s: truncate(s / "object/gaussians.ply")),
            1,
            ("gaussians.ply",),
        )
    )
    add(
        Case(
            "validate: PLY is text",
            V,
            S(lambda s: (s / "object/gaussians.ply").write_text("hello")),
            1,
            ("gaussians.ply",),
        )
    )
    add(
        Case(
            "validate: PLY is a folder",
            V,
            S(
                lambda s: (
                    (s / "object/gaussians.ply").unlink(),
                    (s / "object/gaussians.ply").mkdir(),
                )
            ),
            1,
            ("gaussians.ply", "folder"),
        )
    )
    add(
        Case(
            "validate: object_mesh missing",
            V,
            S(lambda s: meta_set(s, object_mesh="object/m.obj")),
            1,
            ("object_mesh",),
        )
    )
    # -- warnings: valid, but no usable signal
    for what, setup, word in (
        ("no object pixels", S(lambda s: blank(s / "masks/object")), "no object pixels"),
        ("no hand pixels", S(lambda s: blank(s / "masks/hand")), "no hand pixels"),
        (
            "contact outside the video",
            S(
                lambda s: (s / "contact.json").write_text(
                    '{"contact_intervals": [{"start_sec": 90, "end_sec": 99}]}'
                )
            ),
            "none inside the video",
        ),
        (
            "no joint detected",
            S(lambda s: npz_set(s / "joints2d.npz", "conf", lambda x: x * 0)),
            "no joint detected",
        ),
        ("no depth", S(lambda s: _depth(s, lambda d: d * 0)), "no known depth"),
    ):
        add(Case(f"validate warns: {what}", V, setup, 0, ("warning", word)))
    # -- info
    add(
        Case(
            "info: truncated PLY",
            lambda w, s, g: ["info", str(s)],
            S(lambda s: truncate(s / "object/gaussians.ply")),
            2,
            ("gaussians.ply",),
        )
    )
    add(
        Case(
            "info: missing folder",
            lambda w, s, g: ["info", str(w / "nope")],
            code=2,
            says=("nope",),
        )
    )
    add(Case("info: valid", lambda w, s, g: ["info", str(s)], code=0, says=("num_frames",)))
    # -- synth
    sy = lambda *a: lambda w, s, g: ["synth", "--out", str(w / "syn"), "--quiet", *a]  # noqa: E731
    add(Case("synth: --frames 0", sy("--frames", "0"), says=("--frames",)))
    add(Case("synth: --frames 1", sy("--frames", "1"), says=("--frames",)))
    add(Case("synth: --width 0", sy("--width", "0"), says=("--width",)))
    add(Case("synth: unknown --object", sy("--object", "teapot9"), says=("teapot9",)))
    add(
        Case(
            "synth: existing --out",
            sy(),
            lambda w, s, g: (w / "syn").mkdir(),
            says=("--overwrite",),
        )
    )

    # -- import
    def imp(*a):
        return lambda w, s, g: ["import", *[str(x(w)) if callable(x) else x for x in a]]

    up = ["--dynhamr", "d.npz", "--sam3d-ply", "x.ply", "--sam3d-poses", "p.json"]
    o = lambda w: w / "o"  # noqa: E731
    add(Case("import hold: missing build folder", imp("hold", o, lambda w: w / "nobuild"),
             says=("data.npy",)))  # fmt: skip
    add(Case("import hold: build is a file", imp("hold", o, lambda w: w / "seq/meta.json"),
             says=("data.npy",)))  # fmt: skip
    video = lambda f: imp("video", o, "--frames", f, *up)  # noqa: E731
    add(Case("import video: missing video", video(lambda w: w / "v.mp4"),
             says=("no such video",)))  # fmt: skip
    add(Case("import video: folder without images", video(lambda w: w / "seq/masks"),
             says=("no images",)))  # fmt: skip
    add(Case("import video: required options missing", imp("video", o, "--frames", "x.mp4"),
             says=("required",)))  # fmt: skip
    # -- track, refused before any compute
    add(
        Case(
            "track: invalid asset (log-scale 100)",
            lambda w, s, g: track(s, w / "out"),
            S(lambda s: ply_edit(s, scales=lambda x: x * 0 + np.exp(100.0))),
            2,
            ("scale_0..2",),
        )
    )
    add(
        Case(
            "track: 3 Gaussians",
            lambda w, s, g: track(s, w / "out"),
            S(lambda s: few_gaussians(s, 3)),
            2,
            ("gaussians.ply",),
        )
    )
    add(
        Case(
            "track: --out is a file",
            lambda w, s, g: track(s, w / "f"),
            lambda w, s, g: (w / "f").write_text("x"),
            2,
            ("not a folder",),
        )
    )
    add(
        Case(
            "track: --out below a file",
            lambda w, s, g: track(s, w / "f" / "o"),
            lambda w, s, g: (w / "f").write_text("x"),
            2,
            ("is a file",),
        )
    )
    add(
        Case(
            "track: --parallel-chunk 0",
            lambda w, s, g: track(s, w / "o", "--parallel-chunk", "0"),
            says=("--parallel-chunk",),
        )
    )
    add(
        Case(
            "track: unknown --set",
            lambda w, s, g: track(s, w / "o", "--set", "window.nope=1"),
            says=("window.nope",),
        )
    )
    add(
        Case(
            "track: missing --config",
            lambda w, s, g: track(s, w / "o", "--config", "x.toml"),
            says=("x.toml",),
        )
    )
    add(
        Case(
            "track: missing sequence",
            lambda w, s, g: track(w / "none", w / "o"),
            says=("no such folder",),
        )
    )
    # -- track, real runs
    add(
        Case(
            "track: valid run",
            lambda w, s, g: track(s, w / "out"),
            code=0,
            check=outputs_ok,
            timeout=900,
        )
    )
    add(
        Case(
            "track: rerun resumes every window",
            lambda w, s, g: track(s, w / "out"),
            lambda w, s, g: tracked(w, s),
            0,
            check=lambda w, s, g, t: (
                outputs_ok(w, s, g, t)
                or (
                    None
                    if json.loads((w / "out/result.json").read_text())["resumed_windows"] == 3
                    else "did not resume"
                )
            ),
            timeout=900,
        )
    )
    add(
        Case(
            "track: changed init.npz refused",
            lambda w, s, g: track(s, w / "out"),
            lambda w, s, g: (
                tracked(w, s),
                npz_set(s / "init.npz", "object_t", lambda x: x + 0.01),
            ),
            2,
            ("init.npz changed", "--restart"),
            timeout=900,
        )
    )
    add(
        Case(
            "track: changed frame refused",
            lambda w, s, g: track(s, w / "out"),
            lambda w, s, g: (tracked(w, s), touch(s / "rgb/000004.png")),
            2,
            ("rgb/ changed",),
            timeout=900,
        )
    )
    add(
        Case(
            "track: changed settings refused",
            lambda w, s, g: track(s, w / "out", "--set", "weights.sog=2"),
            lambda w, s, g: tracked(w, s),
            2,
            ("config changed",),
            timeout=900,
        )
    )
    add(
        Case(
            "track: corrupt checkpoint manifest",
            lambda w, s, g: track(s, w / "out"),
            lambda w, s, g: (tracked(w, s), (w / "out/checkpoints/manifest.json").write_text("{")),
            2,
            ("manifest", "--restart"),
            timeout=900,
        )
    )
    add(
        Case(
            "track: truncated checkpoint is recomputed",
            lambda w, s, g: track(s, w / "out"),
            lambda w, s, g: (tracked(w, s), truncate(w / "out/checkpoints/window_00001.npz")),
            0,
            ("recomputing window 1",),
            check=outputs_ok,
            timeout=900,
        )
    )
    add(
        Case(
            "track: checkpoint of another run mixed in",
            lambda w, s, g: track(s, w / "out"),
            _mixed_generation,
            2,
            ("another run",),
            timeout=900,
        )
    )
    add(
        Case(
            "track: --restart keeps foreign files",
            lambda w, s, g: track(s, w / "out", "--restart"),
            lambda w, s, g: (tracked(w, s), (w / "out/checkpoints/mine.txt").write_text("x")),
            0,
            check=lambda w, s, g, t: (
                outputs_ok(w, s, g, t)
                or (
                    None if (w / "out/checkpoints/mine.txt").is_file() else "deleted a foreign file"
                )
            ),
            timeout=900,
        )
    )
    add(
        Case(
            "track: leftover temporaries are cleaned",
            lambda w, s, g: track(s, w / "out"),
            _leftover_temporaries,
            0,
            check=outputs_ok,
            timeout=900,
        )
    )
    add(
        Case(
            "track: second run on a locked OUT",
            lambda w, s, g: track(s, w / "out"),
            _hold_lock,
            2,
            ("in use by another", "pid"),
            timeout=300,
        )
    )
    add(
        Case(
            "track: disk full while writing meshes",
            lambda w, s, g: track(s, w / "out", "--meshes", "ply"),
            code=3,
            says=("no space left",),
            runner=_FULL_DISK,
            timeout=900,
            check=None,
        )
    )
    add(
        Case(
            "track: kill -9 during the final write, then rerun",
            lambda w, s, g: track(s, w / "out", "--restart", "--set", "weights.sog=2"),
            lambda w, s, g: tracked(w, s),
            0,
            runner=_KILL_IN_PUBLISH,
            timeout=900,
            check=_after_kill,
        )
    )
    add(
        Case(
            "track: SIGINT",
            lambda w, s, g: track(s, w / "out", "--set", "window.steps=200"),
            code=130,
            says=("the same command resumes",),
            interrupt=(signal.SIGINT, 2.0),
            timeout=900,
        )
    )
    add(
        Case(
            "track: SIGTERM",
            lambda w, s, g: track(s, w / "out", "--set", "window.steps=200"),
            code=143,
            says=("the same command resumes",),
            interrupt=(signal.SIGTERM, 2.0),
            timeout=900,
        )
    )
    # -- eval
    ev = lambda *a: lambda w, s, g: ["eval", *[str(x(w, s, g)) if callable(x) else x for x in a]]  # noqa: E731
    R = lambda w, s, g: w / "res"  # noqa: E731
    G = lambda w, s, g: g  # noqa: E731
    add(
        Case(
            "eval: frame-count mismatch",
            ev(R, "--gt", G),
            lambda w, s, g: _result(w, g, frames=2),
            1,
            ("frames",),
        )
    )
    add(
        Case(
            "eval: no ground truth",
            ev(R, "--gt", lambda w, s, g: s),
            lambda w, s, g: _result(w, g),
            1,
            ("no ground truth",),
        )
    )
    add(
        Case(
            "eval: NaN result",
            ev(R, "--gt", G),
            lambda w, s, g: _result(w, g, nan=True),
            1,
            ("non-finite",),
        )
    )
    add(
        Case(
            "eval: missing result folder",
            ev(lambda w, s, g: w / "nope", "--gt", G),
            code=1,
            says=("nope",),
        )
    )
    add(
        Case(
            "eval: truncated result.npz",
            ev(R, "--gt", G),
            lambda w, s, g: (_result(w, g), truncate(w / "res/result.npz")),
            1,
            ("result.npz",),
        )
    )
    add(
        Case(
            "eval: one bad of two sequences",
            ev(R, lambda w, s, g: w / "nope", "--gt", G, G, "--out", lambda w, s, g: w / "m.json"),
            lambda w, s, g: _result(w, g),
            1,
            ("nope", "1 of 2"),
            check=lambda w, s, g, t: _strict_json(w / "m.json"),
        )
    )
    add(
        Case(
            "eval: untextured PLY ground-truth mesh",
            ev("init", "--gt", G),
            _ply_mesh,
            0,
            ("MPJPE",),
        )
    )
    add(
        Case(
            "eval: init writes nothing into the sequence",
            ev("init", "--gt", G),
            code=0,
            check=nothing_new_in(lambda w, s, g: g),
        )
    )
    add(
        Case(
            "eval: two results for one sequence",
            ev(R, R, "--gt", G),
            lambda w, s, g: _result(w, g),
            2,
            ("2 result(s) for 1",),
        )
    )
    add(
        Case(
            "eval: half-published OUT",
            ev(lambda w, s, g: w / "out", "--gt", G),
            lambda w, s, g: (_result(w, g, folder="out"), (w / "out/checkpoints").mkdir()),
            1,
            ("incomplete",),
        )
    )
    return c


def _depth(seq: Path, fn) -> None:
    np.save(seq / "depth.npy", fn(np.load(seq / "depth.npy")).astype(np.float32))


def _drop(path: Path, key: str) -> None:
    arrays = dict(np.load(path))
    arrays.pop(key)
    np.savez(path, **arrays)


def _ascii_opacity(seq: Path, value: str) -> None:
    from grag_jax.formats import read_gaussian_ply, write_gaussian_ply

    path = seq / "object/gaussians.ply"
    write_gaussian_ply(path, read_gaussian_ply(path), binary=False)
    lines = path.read_text().splitlines()
    end = lines.index("end_header")
    names = [ln.split()[-1] for ln in lines[:end] if ln.startswith("property")]
    row = lines[end + 1].split()
    row[names.index("opacity")] = value
    lines[end + 1] = " ".join(row)
    path.write_text("\n".join(lines) + "\n")


def _result(work: Path, gt: Path, *, frames: int | None = None, nan: bool = False,
            folder: str = "res") -> None:  # fmt: skip
    from grag_jax.evaluation import result_from_initialisation, save_result

    path = save_result(work / folder, result_from_initialisation(gt))
    arrays = dict(np.load(path))
    n = arrays["object_t"].shape[0]
    if frames is not None:
        arrays = {k: (v[:frames] if v.ndim and v.shape[0] == n else v) for k, v in arrays.items()}
    if nan:
        arrays["object_t"] = arrays["object_t"] * np.nan
    np.savez(path, **arrays)


def _ply_mesh(work: Path, seq: Path, gt: Path) -> None:
    import trimesh

    meta = json.loads((gt / "meta.json").read_text())
    mesh = trimesh.load(gt / meta["gt_object_mesh"], force="mesh", process=False)
    trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(gt / "gt/plain.ply")
    meta_set(gt, gt_object_mesh="gt/plain.ply")


def _strict_json(path: Path) -> str | None:
    def refuse(token):
        raise ValueError(f"non-standard token {token}")

    try:
        json.loads(path.read_text(), parse_constant=refuse)
    except (OSError, ValueError) as err:
        return f"{path.name}: {err}"
    return None


def _mixed_generation(work: Path, seq: Path, gt: Path) -> None:
    tracked(work, seq)
    other = run_cli(track(seq, work / "other", "--set", "weights.sog=2"), timeout=900)
    assert other.returncode == 0, other.stderr
    shutil.copy(work / "other/checkpoints/window_00001.npz", work / "out/checkpoints/")


def _leftover_temporaries(work: Path, seq: Path, gt: Path) -> None:
    out = tracked(work, seq)
    (out / ".config.toml.abcd.tmp.toml").write_text("killed")
    (out / ".staging-1-deadbeef").mkdir()
    (out / ".staging-1-deadbeef/result.npz").write_text("half")
    (out / "checkpoints/.window_00002.npz.x1.tmp.npz").write_text("killed")


_HOLDER: list[subprocess.Popen] = []


def _hold_lock(work: Path, seq: Path, gt: Path) -> None:
    proc = subprocess.Popen([sys.executable, "-c", _HOLD_LOCK, str(work / "out")],
                            stdout=subprocess.PIPE, text=True, env=_ENV)  # fmt: skip
    proc.stdout.readline()
    _HOLDER.append(proc)


def _after_kill(work: Path, seq: Path, gt: Path, text: str) -> str | None:
    """The killed run left a folder readers refuse; the same command then completes it."""
    from grag_jax.evaluation import load_result

    try:
        load_result(work / "out")
        return "a half-published folder was accepted by load_result"
    except ValueError:
        pass
    again = run_cli(track(seq, work / "out", "--restart", "--set", "weights.sog=2"), timeout=900)
    if again.returncode != 0:
        return f"rerun failed: {again.stderr[-300:]}"
    problem = outputs_ok(work, seq, gt, text)
    if problem:
        return problem
    return None if "sog = 2" in (work / "out/config.toml").read_text() else "mixed config"


def _snapshot(work: Path) -> dict[Path, int]:
    return {p: p.stat().st_mtime_ns for p in work.rglob("*") if p.is_file()}


def _non_finite_outputs(work: Path, before: dict[Path, int]) -> list[str]:
    """Files the command wrote (new or changed since ``before``) holding NaN/inf or not strict
    JSON; what the case broke on purpose is not the command's output."""
    bad = []
    outputs = ("out", "checkpoints", "other", "res", work.name)
    for path in work.rglob("*"):
        if not path.is_file() or before.get(path) == path.stat().st_mtime_ns:
            continue
        if path.parent.name not in outputs:
            continue
        if path.suffix == ".npz" and path.parent.name != "res":  # res/ holds broken inputs
            try:
                with np.load(path) as data:
                    if any(data[k].dtype.kind == "f" and not np.all(np.isfinite(data[k]))
                           for k in data.files):  # fmt: skip
                        bad.append(str(path.relative_to(work)))
            except Exception:  # noqa: BLE001 - a deliberately truncated file
                pass
        elif path.suffix == ".json" and _strict_json(path):
            bad.append(str(path.relative_to(work)))
    return bad


def run_case(case: Case, base: Path, gt_base: Path, root: Path) -> tuple[str, str]:
    work = root / "".join(ch if ch.isalnum() else "_" for ch in case.name)
    work.mkdir(parents=True)
    seq = Path(shutil.copytree(base, work / "seq"))
    gt = Path(shutil.copytree(gt_base, work / "gtseq"))
    try:
        case.setup(work, seq, gt)
        before = _snapshot(work)
        argv = case.argv(work, seq, gt)
        if case.interrupt is not None:
            sig, delay = case.interrupt
            proc = subprocess.Popen([sys.executable, "-m", "grag_jax", *argv],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                    env=_ENV)  # fmt: skip
            first = work / "out/checkpoints/window_00000.npz"
            deadline = time.time() + case.timeout
            while not first.exists() and proc.poll() is None and time.time() < deadline:
                time.sleep(0.05)
            time.sleep(delay)
            proc.send_signal(sig)
            out, err = proc.communicate(timeout=120)
            code, text = proc.returncode, out + err
        else:
            done = run_cli(argv, timeout=case.timeout, runner=case.runner)
            code, text = done.returncode, done.stdout + done.stderr
    except subprocess.TimeoutExpired:
        return "hang", f"no answer in {case.timeout:.0f} s"
    finally:
        for holder in _HOLDER:
            holder.kill()
            holder.wait()
        _HOLDER.clear()
    if "Traceback (most recent call last)" in text:
        return "traceback", text.strip().splitlines()[-1][:200]
    lies = _non_finite_outputs(work, before)
    if lies:
        return "silent", f"non-finite or invalid JSON in {lies}"
    lowered = text.lower()
    missing = [w for w in case.says if w.lower() not in lowered]
    kill_case = case.runner == _KILL_IN_PUBLISH
    if kill_case and code == -9:
        code = 0  # the kill is the fault; what counts is the check afterwards
    if code != case.code or missing:
        return (
            "silent",
            f"exit {code} (expected {case.code}), missing {missing}: {text.strip()[-200:]}",
        )
    if case.code == 0:
        problem = case.check(work, seq, gt, text) if case.check else None
        return (
            ("silent", problem)
            if problem
            else ("correct", text.strip().splitlines()[-1][:120] if text.strip() else "")
        )
    errors = [ln for ln in text.strip().splitlines() if ln.strip()]
    if errors and errors[0].startswith("usage:") and ": error:" in errors[-1]:
        errors = errors[-1:]  # argparse: its usage synopsis, then one error line
    if case.check:
        problem = case.check(work, seq, gt, text)
        if problem:
            return "silent", problem
    if len([ln for ln in errors if ln.startswith(("error", "eval:", "  "))]) > 8:
        return "silent", "too many lines"
    return "clear error", errors[-1][:160] if errors else ""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=None, help="write the outcomes here")
    parser.add_argument("--only", default=None, help="run the cases whose name contains this")
    parser.add_argument("--keep", type=Path, default=None, help="work folder to keep")
    args = parser.parse_args()

    root = Path(args.keep or tempfile.mkdtemp(prefix="grag-fault-corpus-"))
    root.mkdir(parents=True, exist_ok=True)
    _ENV.update(os.environ)
    _ENV["JAX_COMPILATION_CACHE_DIR"] = str(root / "jax-cache")
    _ENV["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    _ENV["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"
    os.environ.update(_ENV)

    from grag_jax.formats import write_example_sequence

    base = write_example_sequence(root / "base", num_frames=17, width=64, height=48)
    gt_base = root / "gt_base"
    if not gt_base.exists():
        proc = run_cli(["synth", "--object", "mug", "--frames", "4", "--width", "64", "--height",
                        "48", "--out", str(gt_base), "--quiet"], timeout=300)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
    selected = [c for c in cases() if args.only is None or args.only in c.name]
    rows = []
    t0 = time.perf_counter()
    for case in selected:
        t = time.perf_counter()
        outcome, detail = run_case(case, base, gt_base, root / "cases")
        rows.append({"case": case.name, "outcome": outcome, "detail": detail,
                     "seconds": round(time.perf_counter() - t, 2)})  # fmt: skip
        print(f"{outcome:<12} {case.name}  [{detail}]", flush=True)
    counts = Counter(r["outcome"] for r in rows)
    summary = {
        "cases": len(rows),
        "outcomes": {
            k: counts.get(k, 0) for k in ("clear error", "correct", "traceback", "silent", "hang")
        },
        "wall_seconds": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(summary, indent=2))
    if args.json is not None:
        args.json.write_text(json.dumps({"summary": summary, "cases": rows}, indent=2) + "\n")
    if args.keep is None:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
