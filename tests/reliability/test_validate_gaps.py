"""validate refuses what track would trip on, warns of inputs with no usable signal."""

import json
import os
import threading

import numpy as np
import pytest

from grag_jax.formats import (
    GaussianCloud,
    check_sequence,
    example_gaussians,
    read_gaussian_ply,
    validate_sequence,
    write_gaussian_ply,
)


def _messages(problems):
    return [str(p) for p in problems]


@pytest.mark.parametrize("n", [1, 3])
def test_too_few_gaussians_are_refused(sequence_copy, n):
    cloud = example_gaussians(n)
    write_gaussian_ply(sequence_copy / "object/gaussians.ply", cloud)
    (msg,) = _messages(validate_sequence(sequence_copy))
    assert (
        msg.startswith("object/gaussians.ply") and f"{n} Gaussian(s)" in msg and ">= 4" not in msg
    )


def test_log_scales_outside_the_physical_range_are_refused(sequence_copy):
    path = sequence_copy / "object/gaussians.ply"
    cloud = read_gaussian_ply(path)
    scales = np.array(cloud.scales, np.float64)
    scales[5] = np.exp(100.0)  # the file stores log-scale 100
    write_gaussian_ply(
        path, GaussianCloud(cloud.means, cloud.colors, cloud.opacities, scales, cloud.rotations)
    )
    (msg,) = _messages(validate_sequence(sequence_copy))
    assert "scale_0..2" in msg and "first vertex 5" in msg


def test_opacity_logits_outside_the_range_are_refused(sequence_copy):
    path = sequence_copy / "object/gaussians.ply"
    text = path.read_bytes()
    cloud = read_gaussian_ply(path)
    # Write an ASCII PLY by hand with an opacity logit of 200 (a byte, not a logit).
    write_gaussian_ply(path, cloud, binary=False)
    lines = path.read_text().splitlines()
    header_end = lines.index("end_header")
    names = [ln.split()[-1] for ln in lines[:header_end] if ln.startswith("property")]
    row = lines[header_end + 1].split()
    row[names.index("opacity")] = "200"
    lines[header_end + 1] = " ".join(row)
    path.write_text("\n".join(lines) + "\n")
    assert text  # the original was readable
    (msg,) = _messages(validate_sequence(sequence_copy))
    assert "opacity" in msg and "200" in msg


def test_float16_depth_and_arrays_are_refused(sequence_copy):
    depth = np.load(sequence_copy / "depth.npy")
    np.save(sequence_copy / "depth.npy", depth.astype(np.float16))
    cams = dict(np.load(sequence_copy / "cameras.npz"))
    cams["t_wc"] = cams["t_wc"].astype(np.float16)
    np.savez(sequence_copy / "cameras.npz", **cams)
    msgs = _messages(validate_sequence(sequence_copy))
    assert any(m.startswith("depth.npy") and "float16" in m for m in msgs)
    assert any(m.startswith("cameras.npz: t_wc") and "float16" in m for m in msgs)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs named pipes")
def test_named_pipes_are_refused_without_hanging(sequence_copy):
    (sequence_copy / "init.npz").unlink()
    os.mkfifo(sequence_copy / "init.npz")
    (sequence_copy / "rgb/000003.png").unlink()
    os.mkfifo(sequence_copy / "rgb/000003.png")
    result = {}
    worker = threading.Thread(target=lambda: result.update(p=validate_sequence(sequence_copy)))
    worker.daemon = True
    worker.start()
    worker.join(20)
    assert not worker.is_alive(), "validate hung on a named pipe"
    msgs = _messages(result["p"])
    assert any(m.startswith("init.npz") and "not a regular file" in m for m in msgs)
    assert any(m.startswith("rgb/000003.png") and "not a regular file" in m for m in msgs)
    # meta.json as a pipe: refused at once too.
    (sequence_copy / "meta.json").unlink()
    os.mkfifo(sequence_copy / "meta.json")
    worker = threading.Thread(target=lambda: result.update(p=validate_sequence(sequence_copy)))
    worker.daemon = True
    worker.start()
    worker.join(20)
    assert not worker.is_alive()
    assert "not a regular file" in str(result["p"][0])


def test_no_usable_signal_is_a_warning(sequence_copy):
    import cv2

    for folder in ("masks/object", "masks/hand"):
        for png in (sequence_copy / folder).glob("*.png"):
            cv2.imwrite(str(png), np.zeros((48, 64), np.uint8))
    joints = dict(np.load(sequence_copy / "joints2d.npz"))
    joints["conf"] = np.zeros_like(joints["conf"])
    np.savez(sequence_copy / "joints2d.npz", **joints)
    (sequence_copy / "contact.json").write_text(
        json.dumps({"contact_intervals": [{"start_sec": 50.0, "end_sec": 60.0}]})
    )
    report = check_sequence(sequence_copy)
    assert report.problems == []
    warnings = " | ".join(str(w) for w in report.warnings)
    assert "no object pixels" in warnings and "no hand pixels" in warnings
    assert "joints2d.npz: conf" in warnings and "contact.json: contact_intervals" in warnings


def test_missing_folder_is_named_once(tmp_path, cli):
    code, text = cli("validate", tmp_path / "nope")
    assert code == 1
    assert text.count(str(tmp_path / "nope")) == 2  # the header line and the problem line
    assert f"{tmp_path / 'nope'}/" not in text


def test_track_prints_the_warnings(sequence_copy, tmp_path, cli):
    """track prints validate's warnings (here beside a problem, so nothing is computed)."""
    import cv2

    for png in (sequence_copy / "masks/object").glob("*.png"):
        cv2.imwrite(str(png), np.zeros((48, 64), np.uint8))
    (sequence_copy / "init.npz").unlink()  # invalid as well: track stops before compute
    code, text = cli("track", sequence_copy, "--out", tmp_path / "o", "--quiet")
    assert code == 2
    assert "init.npz: missing file" in text and "warning:" in text and "no object pixels" in text
