"""Pictures of SoGs and the ``grag-jax sog-preview`` subcommand."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from grag_jax.cli import main
from grag_jax.sog import (
    ObjectSoG,
    build_image_sog,
    image_sog_panel,
    quadtree_leaves,
    rasterize_gaussians,
    rasterize_image_sog,
    render_object_sog,
)


def test_rasterised_constant_region_keeps_its_colour():
    h, w = 80, 100
    yy, xx = np.mgrid[:h, :w]
    mask = (xx - 50) ** 2 + (yy - 40) ** 2 < 30**2
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[mask] = [200, 40, 90]
    sog, n = build_image_sog(rgb, mask)
    raster, alpha = rasterize_image_sog(sog, h, w)
    covered = alpha > 1e-3
    np.testing.assert_allclose(
        raster[covered], np.tile([200 / 255, 40 / 255, 90 / 255], (covered.sum(), 1)), atol=1e-9
    )
    assert alpha[mask].min() > 0.5  # the mask is covered
    assert alpha[0, 0] < 1e-3  # far outside it is not


def test_weighted_average_between_two_gaussians():
    means = np.array([[10.0, 10.0], [20.0, 10.0]])
    rgb, alpha = rasterize_gaussians(means, [3.0, 3.0], [[1, 0, 0], [0, 0, 1]], 21, 31)
    np.testing.assert_allclose(rgb[10, 15], [0.5, 0, 0.5], atol=1e-12)  # equidistant
    assert rgb[10, 10, 0] > 0.99 and alpha[10, 10] == 1.0


def test_object_render_lands_where_projected():
    sog = ObjectSoG(
        means=np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0]]),
        radii=np.array([0.005, 0.005]),
        colors=np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    )
    K = np.array([[400.0, 0, 50], [0, 400.0, 40], [0, 0, 1]])
    rgb, alpha = render_object_sog(
        sog,
        K,
        np.eye(3),
        np.zeros(3),
        np.eye(3),
        np.array([0.0, 0.0, 0.5]),
        1.0,
        height=80,
        width=100,
    )
    # Centres at (50, 40) and (50 + 400 * 0.05 / 0.5, 40) = (90, 40), sigma 4 px.
    assert alpha[40, 50] == pytest.approx(0.9) and alpha[40, 90] == pytest.approx(0.9)
    np.testing.assert_allclose(rgb[40, 50], [1, 0, 0], atol=1e-6)
    np.testing.assert_allclose(rgb[40, 90], [0, 1, 0], atol=1e-6)
    assert alpha[40, 70] < 1e-3


def test_panel_layout():
    rgb = np.full((30, 40, 3), 77, np.uint8)
    mask = np.zeros((30, 40), bool)
    mask[5:20, 10:30] = True
    sog, _ = build_image_sog(rgb, mask)
    panel = image_sog_panel(rgb, quadtree_leaves(rgb, mask), sog)
    assert panel.shape == (30, 120, 3) and panel.dtype == np.uint8
    np.testing.assert_array_equal(panel[:, :40], rgb)


def test_cli_from_image_and_mask(tmp_path, capsys):
    h, w = 60, 80
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[:, :40] = [255, 0, 0]
    rgb[:, 40:] = [0, 0, 255]
    mask = np.zeros((h, w), np.uint8)
    mask[10:50, 15:65] = 255
    cv2.imwrite(str(tmp_path / "f.png"), rgb[..., ::-1])
    cv2.imwrite(str(tmp_path / "m.png"), mask)
    out = tmp_path / "out"
    code = main(["sog-preview", "--image", str(tmp_path / "f.png"), "--mask",
                 str(tmp_path / "m.png"), "--out", str(out)])  # fmt: skip
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["mask_pixels"] == 40 * 50 and summary["image_gaussians"] > 0
    panel = cv2.imread(str(out / "image_sog.png"))
    assert panel.shape == (h, 3 * w, 3)


def test_cli_needs_inputs(tmp_path, capsys):
    assert main(["sog-preview", "--out", str(tmp_path)]) == 2


@pytest.mark.assets
def test_cli_from_real_asset(shared_assets, tmp_path, capsys):
    out = tmp_path / "donut"
    code = main(["sog-preview", "--asset", str(shared_assets / "splats" / "donut_3dgs.ply"),
                 "--out", str(out), "--width", "160", "--height", "120",
                 "--num-gaussians", "500"])  # fmt: skip
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["object_gaussians"] == 500 and summary["image_gaussians"] > 10
    img = cv2.imread(str(out / "object_sog.png"))
    assert img.shape == (120, 160, 3) and img.std() > 5  # a visible object, not a blank frame


def test_cli_from_sequence(tmp_path, capsys):
    from grag_jax.formats import write_example_sequence

    seq = write_example_sequence(tmp_path / "seq", num_frames=3, width=64, height=48)
    code = main(["sog-preview", "--sequence", str(seq), "--frame", "2", "--out",
                 str(tmp_path / "o")])  # fmt: skip
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frame"] == 2 and summary["pose"] == "init"
    assert cv2.imread(str(tmp_path / "o" / "object_sog.png")).shape == (48, 128, 3)
    assert cv2.imread(str(tmp_path / "o" / "image_sog.png")).shape == (48, 192, 3)
    assert main(["sog-preview", "--sequence", str(seq), "--frame", "9", "--out",
                 str(tmp_path / "o")]) == 2  # fmt: skip
