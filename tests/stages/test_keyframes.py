"""Saddle-balanced keyframe selection."""

from __future__ import annotations

import numpy as np
import pytest

from grag_jax.stages import color_histogram_descriptors, keyframe_costs, select_keyframes


def _clustered(num_clusters=4, per_cluster=10, dim=32, spread=0.05, seed=0):
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(num_clusters, dim))
    labels = np.repeat(np.arange(num_clusters), per_cluster)
    feats = centres[labels] + spread * rng.normal(size=(labels.size, dim))
    order = rng.permutation(labels.size)
    return feats[order], labels[order]


def test_balance_cost_matches_definition():
    feats, _ = _clustered(seed=1)
    costs = keyframe_costs(feats)
    unit = feats / np.linalg.norm(feats, axis=1, keepdims=True)
    sim = unit @ unit.T
    mean_sim = (sim.sum(1) - np.diag(sim)) / (len(feats) - 1)

    def mm(x):
        return (x - x.min()) / (x.max() - x.min())

    expected = (
        np.abs(mm(mean_sim) - 0.5)
        + np.abs(mm(np.linalg.norm(feats, axis=1)) - 0.5)
        + np.abs(mm(feats.var(axis=1)) - 0.5)
    )
    np.testing.assert_allclose(np.asarray(costs.balance), expected, atol=1e-10)
    np.testing.assert_allclose(np.asarray(costs.similarity), sim, atol=1e-12)


def test_selects_one_frame_per_cluster():
    for seed in range(5):
        feats, labels = _clustered(seed=seed)
        picks = select_keyframes(feats, k=4)  # default lambda_div
        assert len(set(picks.tolist())) == 4
        assert sorted(labels[picks].tolist()) == [0, 1, 2, 3], seed


def test_without_diversity_it_takes_the_cheapest_frames():
    feats, labels = _clustered(seed=3)
    costs = np.asarray(keyframe_costs(feats).balance)
    picks = select_keyframes(feats, k=4, lambda_div=0.0)
    np.testing.assert_array_equal(picks, np.argsort(costs, kind="stable")[:4])
    # First pick is the lowest balance cost whatever lambda_div is.
    assert select_keyframes(feats, k=4, lambda_div=5.0)[0] == np.argmin(costs)


def test_diverse_beats_redundant():
    # 30 near-duplicates of one view and one frame of each of three other views: the
    # diversity penalty picks the three rare views and a single duplicate.
    rng = np.random.default_rng(7)
    base = rng.normal(size=(4, 16))
    feats = np.concatenate([base[:1] + 0.01 * rng.normal(size=(30, 16)), base[1:]])
    picks = select_keyframes(feats, k=4, lambda_div=2.0)
    assert set(picks.tolist()) >= {30, 31, 32}
    # The only repeated view is the duplicated one, and it appears exactly once.
    assert np.sum(picks < 30) == 1


def test_invalid_frames_are_never_selected_and_errors():
    feats, _ = _clustered(seed=2)
    valid = np.ones(len(feats), bool)
    valid[::2] = False
    picks = select_keyframes(feats, k=4, valid=valid)
    assert valid[picks].all()
    with pytest.raises(ValueError, match="cannot select"):
        select_keyframes(feats[:3], k=4)
    with pytest.raises(ValueError, match="frames, dim"):
        select_keyframes(feats[0], k=1)


def test_constant_statistics_are_neutral():
    # Unit-norm descriptors: the norm statistic is constant and must not produce NaN.
    feats, _ = _clustered(seed=4)
    feats = feats / np.linalg.norm(feats, axis=1, keepdims=True)
    costs = keyframe_costs(feats)
    np.testing.assert_allclose(np.asarray(costs.norm), 0.5)
    assert np.isfinite(np.asarray(costs.balance)).all()


def test_colour_histogram_fallback_separates_views():
    # An object whose visible colours change with the view: three views, red / green / blue
    # sides, plus frames where the object is hidden.
    rng = np.random.default_rng(0)
    frames, masks, views = [], [], []
    colours = np.array([[220, 30, 30], [30, 200, 40], [40, 50, 210]])
    for t in range(18):
        view = t % 3
        img = rng.integers(0, 255, size=(24, 24, 3)).astype(np.uint8)
        mask = np.zeros((24, 24), bool)
        if t not in (4, 11):
            mask[6:18, 5:19] = True
            noise = rng.integers(-15, 16, size=(12, 14, 3))
            img[6:18, 5:19] = np.clip(colours[view] + noise, 0, 255)
        frames.append(img)
        masks.append(mask)
        views.append(view)
    desc, valid = color_histogram_descriptors(np.stack(frames), np.stack(masks), bins=8)
    assert desc.shape == (18, 512)
    np.testing.assert_array_equal(~valid, np.isin(np.arange(18), [4, 11]))
    np.testing.assert_allclose(desc[valid].sum(1), 1.0)
    picks = select_keyframes(desc, k=3, valid=valid)
    assert sorted(np.asarray(views)[picks].tolist()) == [0, 1, 2]


def test_the_documented_diversity_weight_is_the_default():
    """One value of lambda_div: the code's default, and every number the docs give for it."""
    import inspect
    import re
    from pathlib import Path

    default = inspect.signature(select_keyframes).parameters["lambda_div"].default
    root = Path(__file__).resolve().parents[2]
    texts = {p.name: p.read_text() for p in [root / "README.md", *(root / "docs").glob("*.md")]}
    texts["stages._keyframes"] = inspect.getmodule(select_keyframes).__doc__
    pattern = r"lambda_div`{0,2}\s*(?:=|defaults to)\s*([0-9.]+)"
    stated = {(name, float(v)) for name, text in texts.items() for v in re.findall(pattern, text)}
    assert {name for name, _ in stated} >= {"IMPORT.md", "stages._keyframes"}
    assert all(v == default for _, v in stated), (default, stated)
