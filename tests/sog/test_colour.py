"""The colours the SoG colour kernel compares (``grag_jax.sog.colour_features``)."""

import numpy as np
import pytest

from grag_jax.config import ConfigError, load_config
from grag_jax.formats import GaussianCloud
from grag_jax.sog import CHROMATICITY_FLOOR, COLOUR_SPACES, colour_features
from grag_jax.tracker import object_models

SIGMA_C = 0.15  # the paper's colour-kernel bandwidth


def _kernel(a, b):
    d2 = np.sum((a - b) ** 2, axis=-1)
    return np.exp(-0.5 * d2 / SIGMA_C**2)


def test_rgb_is_unchanged():
    c = np.random.default_rng(0).uniform(size=(5, 3)).astype(np.float32)
    out = colour_features(c, "rgb")
    np.testing.assert_array_equal(out, c)
    assert out.dtype == c.dtype


def test_chromaticity_ignores_shading_and_keeps_hue():
    # Lambertian shading scales the albedo by ambient + (1 - ambient) cos: down to 0.35.
    rng = np.random.default_rng(1)
    albedo = rng.uniform(0.3, 1.0, size=(200, 3))
    shade = rng.uniform(0.35, 1.0, size=(200, 1))
    shaded = albedo * shade
    rgb_match = _kernel(albedo, shaded)
    chroma_match = _kernel(*(colour_features(c, "chromaticity") for c in (albedo, shaded)))
    # In RGB a shaded surface often looks like another colour to the kernel; in chromaticity
    # it looks like itself.
    assert np.median(rgb_match) < 0.6
    assert chroma_match.min() > 0.8
    # Hues stay apart: red, green, blue and grey, all at full brightness.
    hues = colour_features(
        np.array([[0.9, 0.1, 0.1], [0.1, 0.9, 0.1], [0.1, 0.1, 0.9], [0.6, 0.6, 0.6]]),
        "chromaticity",
    )
    cross = _kernel(hues[:, None], hues[None])
    assert np.all(cross[~np.eye(4, dtype=bool)] < 0.01)


def test_chromaticity_keeps_black_apart_from_white_and_is_finite_at_zero():
    out = colour_features(
        np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.02, 0.02, 0.02]]), "chromaticity"
    )
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(out[0], 0.0)
    np.testing.assert_allclose(out[1], 1.0 / (3.0 + CHROMATICITY_FLOOR))
    # Near-black has no reliable hue: it maps towards 0, not onto white's chromaticity.
    assert np.all(out[2] < 0.5 * out[1])


def test_unknown_space_names_it():
    with pytest.raises(ValueError, match="colour space 'hsv'"):
        colour_features(np.zeros((1, 3)), "hsv")


def test_the_config_accepts_exactly_the_colour_spaces_there_are():
    # The config layer validates sog.colour_space without importing grag_jax.sog.
    for space in COLOUR_SPACES:
        assert load_config(overrides=[f"sog.colour_space={space}"]).sog.colour_space == space
    with pytest.raises(ConfigError, match="colour_space"):
        load_config(overrides=["sog.colour_space=hsv"])


def test_object_models_compare_the_configured_colours():
    rng = np.random.default_rng(2)
    n = 64
    cloud = GaussianCloud(
        means=rng.normal(scale=0.03, size=(n, 3)).astype(np.float32),
        colors=rng.uniform(0.2, 1.0, size=(n, 3)).astype(np.float32),
        opacities=np.ones(n, np.float32),
        scales=np.full((n, 3), 0.003, np.float32),
        rotations=np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (n, 1)),
    )
    for space in ("rgb", "chromaticity"):
        config = load_config(overrides=["sog.num_object_gaussians=32", f"sog.colour_space={space}"])
        sog, _ = object_models(cloud, config)
        rgb_config = config.replace(**{"sog.colour_space": "rgb"})
        raw, _ = object_models(cloud, rgb_config)
        np.testing.assert_allclose(
            np.asarray(sog.colors), colour_features(np.asarray(raw.colors), space), rtol=1e-6
        )
