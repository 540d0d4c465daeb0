"""3DGS PLY reading and writing."""

from __future__ import annotations

import numpy as np
import pytest

from grag_jax.formats._gaussian_ply import (
    SH_C0,
    GaussianCloud,
    GaussianPlyError,
    read_gaussian_ply,
    write_gaussian_ply,
)


def _random_cloud(n=50, seed=0) -> GaussianCloud:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    colors = rng.uniform(0, 1, (n, 3))
    colors[0] = [0.0, 1.0, 0.5]  # the clip bounds must survive a round trip
    return GaussianCloud(
        means=rng.normal(size=(n, 3)).astype(np.float32),
        colors=colors.astype(np.float32),
        opacities=rng.uniform(0.01, 0.99, n).astype(np.float32),
        scales=np.exp(rng.uniform(-8, -2, (n, 3))).astype(np.float32),
        rotations=q.astype(np.float32),
    )


def _assert_close(a: GaussianCloud, b: GaussianCloud):
    # float32 storage: relative error of a few ulp after log/exp and logit/sigmoid.
    np.testing.assert_allclose(a.means, b.means, rtol=0, atol=0)
    np.testing.assert_allclose(a.colors, b.colors, rtol=0, atol=2e-7)
    np.testing.assert_allclose(a.opacities, b.opacities, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(a.scales, b.scales, rtol=2e-6)
    np.testing.assert_allclose(a.rotations, b.rotations, rtol=0, atol=2e-7)


@pytest.mark.parametrize("binary", [True, False])
@pytest.mark.parametrize("normals", [True, False])
def test_round_trip(tmp_path, binary, normals):
    cloud = _random_cloud()
    path = write_gaussian_ply(tmp_path / "c.ply", cloud, binary=binary, normals=normals)
    back = read_gaussian_ply(path)
    assert back.means.dtype == np.float32
    _assert_close(cloud, back)


def _write_raw(path, names, table, fmt="binary_little_endian", extra_header=""):
    header = f"ply\nformat {fmt} 1.0\n{extra_header}element vertex {len(table)}\n"
    header += "".join(f"property float {n}\n" for n in names) + "end_header\n"
    with open(path, "wb") as fh:
        fh.write(header.encode())
        if fmt == "ascii":
            np.savetxt(fh, table, fmt="%.9g")
        else:
            fh.write(table.astype("<f4" if "little" in fmt else ">f4").tobytes())


_NAMES = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
          "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]  # fmt: skip


def _raw_table(n=7, seed=1):
    rng = np.random.default_rng(seed)
    t = rng.normal(size=(n, len(_NAMES))).astype(np.float32)
    t[:, 3:6] *= 4.0  # some colours beyond the [0, 1] clip
    return t


@pytest.mark.parametrize("fmt", ["binary_little_endian", "binary_big_endian", "ascii"])
def test_conversion_and_extra_properties(tmp_path, fmt):
    table = _raw_table()
    names = ["transform", *_NAMES[:6], "f_rest_0", *_NAMES[6:], "extra"]
    extra = np.random.default_rng(2).normal(size=(len(table), 1)).astype(np.float32)
    full = np.concatenate([extra, table[:, :6], extra, table[:, 6:], extra], axis=1)
    path = tmp_path / "raw.ply"
    _write_raw(path, names, full, fmt=fmt, extra_header="comment made by a test\n")
    c = read_gaussian_ply(path)
    t = table.astype(np.float64)
    np.testing.assert_allclose(c.means, t[:, 0:3], rtol=1e-7)
    np.testing.assert_allclose(c.colors, np.clip(0.5 + SH_C0 * t[:, 3:6], 0, 1), atol=1e-7)
    assert c.colors.min() == 0.0 and c.colors.max() == 1.0
    np.testing.assert_allclose(c.opacities, 1 / (1 + np.exp(-t[:, 6])), rtol=1e-6)
    np.testing.assert_allclose(c.scales, np.exp(t[:, 7:10]), rtol=1e-6)
    q = t[:, 10:14] / np.linalg.norm(t[:, 10:14], axis=1, keepdims=True)
    np.testing.assert_allclose(c.rotations, q, atol=1e-7)


def test_missing_property_is_named(tmp_path):
    table = _raw_table()
    path = tmp_path / "mesh.ply"
    _write_raw(path, [n for n in _NAMES if n != "opacity"], np.delete(table, 6, axis=1))
    with pytest.raises(GaussianPlyError, match=r"mesh\.ply.*not a 3DGS.*'opacity'"):
        read_gaussian_ply(path)


def test_truncated_file(tmp_path):
    path = tmp_path / "t.ply"
    _write_raw(path, _NAMES, _raw_table(n=10))
    data = path.read_bytes()
    path.write_bytes(data[:-5])
    with pytest.raises(GaussianPlyError, match=r"t\.ply: truncated.*10 vertices"):
        read_gaussian_ply(path)


def test_truncated_ascii(tmp_path):
    path = tmp_path / "a.ply"
    _write_raw(path, _NAMES, _raw_table(n=10), fmt="ascii")
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:-3]) + "\n")
    with pytest.raises(GaussianPlyError, match="truncated"):
        read_gaussian_ply(path)


@pytest.mark.parametrize(
    "content, message",
    [
        (b"not a ply at all", "missing 'ply' magic"),
        (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\n", "no 'end_header'"),
        (b"ply\nformat weird 1.0\nelement vertex 0\nend_header\n", "unsupported"),
        (b"ply\nformat ascii 1.0\nelement face 0\nend_header\n", "no 'vertex' element"),
        (
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty flaot x\nend_header\n",
            "unknown property",
        ),
    ],
)
def test_malformed_header(tmp_path, content, message):
    path = tmp_path / "bad.ply"
    path.write_bytes(content)
    with pytest.raises(GaussianPlyError, match=message):
        read_gaussian_ply(path)


def test_non_finite_and_zero_quaternion(tmp_path):
    table = _raw_table()
    table[3, 1] = np.nan
    path = tmp_path / "nan.ply"
    _write_raw(path, _NAMES, table)
    with pytest.raises(GaussianPlyError, match="non-finite x/y/z.*vertex 3"):
        read_gaussian_ply(path)
    table = _raw_table()
    table[2, 10:14] = 0.0
    _write_raw(path, _NAMES, table)
    with pytest.raises(GaussianPlyError, match="zero quaternion.*vertex 2"):
        read_gaussian_ply(path)


def test_missing_file(tmp_path):
    with pytest.raises(GaussianPlyError, match="cannot read"):
        read_gaussian_ply(tmp_path / "nope.ply")


def test_cloud_shape_check():
    with pytest.raises(ValueError, match="GaussianCloud.scales"):
        GaussianCloud(
            means=np.zeros((3, 3)),
            colors=np.zeros((3, 3)),
            opacities=np.zeros(3),
            scales=np.zeros((2, 3)),
            rotations=np.zeros((3, 4)),
        )


@pytest.mark.assets
@pytest.mark.parametrize(
    "name, count", [("donut_3dgs.ply", 45624), ("fruit_drops_minimal_3dgs.ply", 4721)]
)
def test_real_files(shared_assets, name, count, tmp_path):
    c = read_gaussian_ply(shared_assets / "splats" / name)
    assert c.num_gaussians == count
    for field in ("means", "colors", "opacities", "scales", "rotations"):
        assert np.all(np.isfinite(getattr(c, field))), field
    assert np.all(c.scales > 0) and np.all(c.scales < 1.0)  # metres: object-sized splats
    assert 0.0 <= c.colors.min() and c.colors.max() <= 1.0
    assert 0.0 < c.opacities.min() and c.opacities.max() < 1.0
    np.testing.assert_allclose(np.linalg.norm(c.rotations, axis=1), 1.0, atol=1e-6)
    extent = c.means.max(axis=0) - c.means.min(axis=0)
    assert np.all(extent > 0.01) and np.all(extent < 5.0)
    if name.startswith("donut"):
        # The asset's README: a ~0.21 m donut.
        assert 0.15 < extent[:2].max() < 0.3
    back = read_gaussian_ply(write_gaussian_ply(tmp_path / name, c))
    _assert_close(c, back)
