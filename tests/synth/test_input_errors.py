"""`perturb_inputs`: a sequence's copy with camera and colour errors, the truth unchanged."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from grag_jax.formats import validate_sequence, write_example_sequence
from grag_jax.synth import InputErrors, perturb_inputs

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    return write_example_sequence(tmp_path_factory.mktemp("seq") / "s", num_frames=40, seed=3)


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != "input_errors.json"
    }


def test_no_errors_is_an_exact_copy(sequence, tmp_path):
    out = perturb_inputs(sequence, tmp_path / "same", InputErrors())
    before, after = _files(sequence), _files(out)
    assert before.keys() == after.keys()
    changed = [name for name in before if before[name] != after[name]]
    # cameras.npz is written again (same arrays); everything else is the same bytes.
    assert changed in ([], ["cameras.npz"])
    a, b = np.load(sequence / "cameras.npz"), np.load(out / "cameras.npz")
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert validate_sequence(out) == []


def test_white_balance_scales_each_channel_and_nothing_else(sequence, tmp_path):
    gains = (1.1, 1.0, 0.8)
    out = perturb_inputs(sequence, tmp_path / "wb", InputErrors(white_balance=gains))
    frame = sorted((sequence / "rgb").iterdir())[5].name
    src = cv2.imread(str(sequence / "rgb" / frame))[..., ::-1].astype(float)
    dst = cv2.imread(str(out / "rgb" / frame))[..., ::-1].astype(float)
    for c, g in enumerate(gains):
        unclipped = src[..., c] * g < 254.5
        np.testing.assert_allclose(dst[..., c][unclipped], src[..., c][unclipped] * g, atol=0.5)
        assert np.all(dst[..., c][~unclipped] == 255)
    assert not np.array_equal(src, dst)
    before, after = _files(sequence), _files(out)
    rest = [n for n in before if not n.startswith("rgb") and n != "cameras.npz"]
    assert rest and all(before[n] == after[n] for n in rest)
    assert validate_sequence(out) == []


def test_focal_factor_scales_the_focal_lengths_only(sequence, tmp_path):
    out = perturb_inputs(sequence, tmp_path / "f", InputErrors(focal_factor=1.05))
    a, b = np.load(sequence / "cameras.npz"), np.load(out / "cameras.npz")
    np.testing.assert_allclose(b["K"][:, 0, 0], 1.05 * a["K"][:, 0, 0], rtol=1e-12)
    np.testing.assert_allclose(b["K"][:, 1, 1], 1.05 * a["K"][:, 1, 1], rtol=1e-12)
    np.testing.assert_array_equal(b["K"][:, :2, 2], a["K"][:, :2, 2])
    np.testing.assert_array_equal(b["R_wc"], a["R_wc"])
    np.testing.assert_array_equal(b["t_wc"], a["t_wc"])


def test_camera_jitter_has_the_asked_size_and_is_recorded(sequence, tmp_path):
    errors = InputErrors(camera_rotation_deg=0.5, camera_translation_m=0.004)
    out = perturb_inputs(sequence, tmp_path / "cam", errors, seed=11)
    a, b = np.load(sequence / "cameras.npz"), np.load(out / "cameras.npz")
    turn = np.einsum("nij,nkj->nik", b["R_wc"], a["R_wc"])  # R' R^T
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", b["R_wc"], b["R_wc"]),
        np.broadcast_to(np.eye(3), b["R_wc"].shape),
        atol=1e-12,
    )
    angles = np.degrees(np.linalg.norm(Rotation.from_matrix(turn).as_rotvec(), axis=1))
    record = json.loads((out / "input_errors.json").read_text())
    np.testing.assert_allclose(angles, record["camera_rotation_error_deg"], atol=1e-9)
    # 40 frames of a 3-axis normal with std 0.5 deg per axis: RMS angle 0.5 * sqrt(3).
    rms = np.sqrt(np.mean(angles**2))
    assert 0.6 < rms < 1.2
    offsets = b["t_wc"] - np.einsum("nij,nj->ni", turn, a["t_wc"])
    np.testing.assert_allclose(offsets, record["camera_translation_error_m"], atol=1e-12)
    assert 0.002 < np.std(offsets) < 0.006
    again = perturb_inputs(sequence, tmp_path / "cam2", errors, seed=11)
    np.testing.assert_array_equal(np.load(again / "cameras.npz")["R_wc"], b["R_wc"])
    assert validate_sequence(out) == []


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"white_balance": (1.0, 0.0, 1.0)}, "white_balance"),
        ({"white_balance": (1.0, 1.0)}, "white_balance"),
        ({"focal_factor": float("nan")}, "focal_factor"),
        ({"camera_rotation_deg": -1.0}, "camera_rotation_deg"),
    ],
)
def test_bad_errors_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=f"InputErrors.{field}"):
        InputErrors(**kwargs)


def test_the_benchmark_script_copies_a_suite(sequence, tmp_path):
    suite = tmp_path / "suite"
    suite.mkdir()
    (suite / "a").symlink_to(sequence, target_is_directory=True)
    script = ROOT / "benchmarks" / "perturb_inputs.py"
    run = subprocess.run(
        [
            sys.executable,
            str(script),
            "--suite",
            str(suite),
            "--out",
            str(tmp_path / "err"),
            "--white-balance",
            "0.1",
            "--focal-error",
            "0.05",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 0, run.stderr
    record = json.loads((tmp_path / "err" / "a" / "input_errors.json").read_text())
    assert all(0.9 <= g <= 1.1 for g in record["white_balance"])
    assert record["focal_factor"] in (pytest.approx(0.95), pytest.approx(1.05))
    bad = subprocess.run(
        [sys.executable, str(script), "--suite", str(tmp_path / "none"), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert bad.returncode == 2 and "no such folder" in bad.stderr and "Traceback" not in bad.stderr
    broken = tmp_path / "broken" / "b"
    broken.mkdir(parents=True)
    (broken / "meta.json").write_text("{}")
    run = subprocess.run(
        [sys.executable, str(script), "--suite", str(broken.parent), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 2 and "cameras.npz: missing" in run.stderr
    assert "Traceback" not in run.stderr
