"""Image SoG: the vectorised quadtree against its specification."""

from __future__ import annotations

import numpy as np
import pytest

from grag_jax.sog import (
    ImageSoG,
    SoGOverflowError,
    build_image_sog,
    build_image_sogs,
    quadtree_leaves,
)


def _blocks(layout, cell, colours):
    """An image whose block (i, j) of ``cell`` px has colour ``colours[layout[i][j]]``."""
    layout = np.asarray(layout)
    img = np.zeros((layout.shape[0] * cell, layout.shape[1] * cell, 3), np.uint8)
    for i in range(layout.shape[0]):
        for j in range(layout.shape[1]):
            img[i * cell : (i + 1) * cell, j * cell : (j + 1) * cell] = colours[layout[i, j]]
    return img


def _var(pixels_uint8):
    return (pixels_uint8.reshape(-1, 3) / 255.0).var(axis=0).mean()


def test_piecewise_constant_grid_one_leaf_per_cell():
    # 64x64, fully masked: the top-left 32-px quadrant is one constant cell, the other three
    # quadrants hold four contrasting 16-px cells each. Expect 1 + 12 leaves, exact colours.
    colours = np.array(
        [[10, 200, 30], [255, 0, 0], [0, 0, 255], [250, 250, 250], [0, 0, 0]], np.uint8
    )
    layout = [
        [0, 0, 1, 2],
        [0, 0, 3, 4],
        [2, 3, 4, 1],
        [1, 4, 2, 3],
    ]
    img = _blocks(layout, 16, colours)
    mask = np.ones(img.shape[:2], bool)
    for qy in (0, 32):
        for qx in (0, 32):
            if (qx, qy) != (0, 0):
                assert _var(img[qy : qy + 32, qx : qx + 32]) > 0.04  # precondition
    leaves = quadtree_leaves(img, mask)
    assert len(leaves) == 13
    got = {tuple(b): i for i, b in enumerate(leaves.boxes.tolist())}
    expected = {(0, 0, 32, 32): (0, 0)}
    for i in range(4):
        for j in range(4):
            if i >= 2 or j >= 2:
                expected[(16 * j, 16 * i, 16 * j + 16, 16 * i + 16)] = (i, j)
    assert set(got) == set(expected)
    for box, (i, j) in expected.items():
        k = got[box]
        colour = colours[np.asarray(layout)[i, j]] / 255.0
        np.testing.assert_allclose(leaves.colors[k], colour, rtol=0, atol=1e-12)
        x0, y0, x1, y1 = box
        np.testing.assert_allclose(leaves.means[k], [(x0 + x1 - 1) / 2, (y0 + y1 - 1) / 2])
        assert leaves.counts[k] == (x1 - x0) * (y1 - y0)
        assert leaves.sigmas[k] == pytest.approx((x1 - x0) / 2)
        assert leaves.variances[k] == pytest.approx(0.0, abs=1e-12)

    sog, n = build_image_sog(img, mask, max_gaussians=32)
    assert n == 13 and int(sog.valid.sum()) == 13 and sog.means.shape == (32, 2)
    assert np.all(sog.sigmas[~sog.valid] == 1.0) and np.all(sog.counts[~sog.valid] == 0)


def test_empty_mask_gives_no_gaussians():
    rgb = np.full((40, 50, 3), 128, np.uint8)
    sog, n = build_image_sog(rgb, np.zeros((40, 50), bool), max_gaussians=16)
    assert n == 0
    assert sog.valid.shape == (16,) and not sog.valid.any()
    assert np.all(np.isfinite(sog.means)) and np.all(sog.sigmas > 0)


def _scene(seed=0, h=120, w=160):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:h, :w]
    mask = ((xx - 70) / 45.0) ** 2 + ((yy - 60) / 35.0) ** 2 < 1.0
    mask[55:65, 100:130] = True  # a handle: non-convex support
    mask[50:58, 60:70] = False  # a hole
    base = _blocks(rng.integers(0, 6, (h // 8 + 1, w // 8 + 1)), 8, rng.integers(0, 256, (6, 3)))
    rgb = np.clip(base[:h, :w] + rng.normal(0, 6, (h, w, 3)), 0, 255).astype(np.uint8)
    return rgb, mask


def test_leaves_partition_the_mask():
    rgb, mask = _scene()
    leaves = quadtree_leaves(rgb, mask)
    assert len(leaves) > 20
    cover = np.zeros(mask.shape, np.int64)
    for x0, y0, x1, y1 in leaves.boxes:
        cover[y0:y1, x0:x1] += 1
    assert cover.max() == 1  # leaves are disjoint
    assert np.all(cover[mask] == 1)  # and every mask pixel is in one
    assert leaves.counts.sum() == mask.sum()
    # Count-weighted statistics reproduce the whole mask's moments exactly.
    vv, uu = np.nonzero(mask)
    w = leaves.counts[:, None]
    np.testing.assert_allclose((w * leaves.means).sum(0) / w.sum(), [uu.mean(), vv.mean()])
    np.testing.assert_allclose(
        (w * leaves.colors).sum(0) / w.sum(), (rgb[mask] / 255.0).mean(0), rtol=1e-12
    )
    assert leaves.depths.max() <= 6 and np.all(leaves.sigmas >= 0.5)
    sizes = leaves.boxes[:, 2:] - leaves.boxes[:, :2]
    assert sizes.min() >= 8


def _reference(rgb, mask, max_depth, thr, min_cell, pad, ratio):
    """Per-cell recursive reference of the rules in docs/SOG.md, slow but obvious."""
    h, w = mask.shape
    ys, xs = np.nonzero(mask)
    if ys.size == 0:
        return {}
    img = rgb / 255.0
    root = (max(xs.min() - pad, 0), max(ys.min() - pad, 0),
            min(xs.max() + 1 + pad, w), min(ys.max() + 1 + pad, h))  # fmt: skip
    out = {}

    def visit(x0, y0, x1, y1, d):
        m = mask[y0:y1, x0:x1]
        n = int(m.sum())
        area = (x1 - x0) * (y1 - y0)
        if n == 0 or n < ratio * area:
            return
        px = img[y0:y1, x0:x1][m]
        var = px.var(axis=0).mean()
        sx, sy = (x1 - x0) >= 2 * min_cell, (y1 - y0) >= 2 * min_cell
        if (n == area and var <= thr) or d == max_depth or not (sx or sy):
            vv, uu = np.nonzero(m)
            rx = (uu.max() - uu.min() + 1) / 2
            ry = (vv.max() - vv.min() + 1) / 2
            out[(x0, y0, x1, y1)] = (
                np.array([uu.mean() + x0, vv.mean() + y0]),
                np.sqrt(rx * ry),
                px.mean(0),
                n,
            )
            return
        xm = (x0 + x1) // 2 if sx else x1
        ym = (y0 + y1) // 2 if sy else y1
        for c in ((x0, y0, xm, ym), (xm, y0, x1, ym), (x0, ym, xm, y1), (xm, ym, x1, y1)):
            if c[2] > c[0] and c[3] > c[1]:
                visit(*c, d + 1)

    visit(*root, 0)
    return out


@pytest.mark.parametrize(
    "seed, params",
    [
        (0, dict(max_depth=6, thr=0.04, min_cell=8, pad=2, ratio=1e-6)),
        (1, dict(max_depth=3, thr=0.01, min_cell=4, pad=0, ratio=1e-6)),
        (2, dict(max_depth=6, thr=0.1, min_cell=3, pad=5, ratio=0.3)),
    ],
)
def test_matches_recursive_reference(seed, params):
    rgb, mask = _scene(seed)
    ref = _reference(rgb, mask, **params)
    leaves = quadtree_leaves(
        rgb,
        mask,
        max_depth=params["max_depth"],
        variance_threshold=params["thr"],
        min_cell=params["min_cell"],
        padding=params["pad"],
        min_valid_ratio=params["ratio"],
    )
    got = {tuple(b): i for i, b in enumerate(leaves.boxes.tolist())}
    assert set(got) == set(ref)
    for box, (mu, sigma, colour, n) in ref.items():
        i = got[box]
        assert leaves.counts[i] == n
        np.testing.assert_allclose(leaves.means[i], mu, rtol=1e-12)
        np.testing.assert_allclose(leaves.sigmas[i], sigma, rtol=1e-12)
        np.testing.assert_allclose(leaves.colors[i], colour, rtol=1e-9, atol=1e-12)


def test_uniform_interiors_unsplit_boundaries_refined():
    h = w = 200
    yy, xx = np.mgrid[:h, :w]
    mask = (xx - 100) ** 2 + (yy - 100) ** 2 < 80**2
    rgb = np.full((h, w, 3), 90, np.uint8)
    leaves = quadtree_leaves(rgb, mask)
    sizes = leaves.boxes[:, 2:] - leaves.boxes[:, :2]
    full = leaves.counts == sizes.prod(axis=1)
    # Interior: large cells stay whole. Boundary: refined down to the smallest allowed cell.
    assert sizes[full].max() >= 40
    assert np.all(sizes[~full] < 16)
    np.testing.assert_allclose(leaves.colors, 90 / 255.0, atol=1e-12)


def test_deterministic_and_float_input():
    rgb, mask = _scene(3)
    a, na = build_image_sog(rgb, mask)
    b, nb = build_image_sog(rgb.copy(), mask.copy())
    c, nc = build_image_sog(rgb / 255.0, mask.astype(np.uint8))
    assert na == nb == nc
    for field in ("means", "sigmas", "colors", "counts", "valid"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
        np.testing.assert_array_equal(getattr(a, field), getattr(c, field))


def test_overflow_is_reported():
    rgb, mask = _scene(4)
    n = len(quadtree_leaves(rgb, mask))
    with pytest.raises(SoGOverflowError, match=f"{n} quadtree leaves but max_gaussians=10"):
        build_image_sog(rgb, mask, max_gaussians=10)
    with pytest.warns(RuntimeWarning, match="overflow"):
        sog, count = build_image_sog(rgb, mask, max_gaussians=10, on_overflow="keep_largest")
    assert count == n > 10 and sog.valid.all()
    leaves = quadtree_leaves(rgb, mask)
    assert sorted(sog.counts.tolist()) == sorted(np.sort(leaves.counts)[-10:].tolist())


def test_window_stack_static_shape():
    frames = [_scene(s) for s in range(3)]
    rgb = np.stack([f[0] for f in frames])
    mask = np.stack([f[1] for f in frames])
    mask[1] = False
    sog, counts = build_image_sogs(rgb, mask, max_gaussians=256)
    assert isinstance(sog, ImageSoG)
    assert sog.means.shape == (3, 256, 2) and sog.valid.shape == (3, 256)
    assert counts[1] == 0 and np.array_equal(sog.num_valid(), counts)
    single, n0 = build_image_sog(rgb[2], mask[2], max_gaussians=256)
    np.testing.assert_array_equal(sog.means[2], single.means)
    with pytest.raises(SoGOverflowError, match="frame 0"):
        build_image_sogs(rgb, mask, max_gaussians=5)


def test_bad_input():
    with pytest.raises(ValueError, match="mask must have shape"):
        build_image_sog(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 5), bool))
    with pytest.raises(ValueError, match="rgb must have shape"):
        build_image_sog(np.zeros((4, 4)), np.zeros((4, 4), bool))
