"""Configuration: the paper's defaults, strict loading, overrides, TOML round trip."""

import dataclasses

import pytest

from grag_jax.config import ConfigError, GragConfig, load_config, to_toml


def test_default_file_equals_dataclass_defaults():
    config = load_config()
    assert config == GragConfig()
    assert (config.window.size, config.window.stride, config.window.steps) == (8, 7, 100)
    opt = config.optimizer
    assert (opt.beta1, opt.beta2, opt.weight_decay) == (0.9, 0.95, 0.0)
    # The hand scale is held (ours: the depth map's scale is estimated instead).
    assert opt.lr_object_translation == 2.5e-3 and opt.lr_hand_scale == 0.0
    assert opt.lr_depth_scale == 1e-3 and opt.depth_scale_clamp == (0.8, 1.25)
    assert opt.object_scale_clamp == (0.75, 2.0) and opt.hand_scale_clamp == (0.98, 1.04)
    w = config.weights
    assert (w.sog, w.joints2d, w.depth, w.silhouette, w.contact, w.smoothness, w.penetration) == (
        0.05,
        50.0,
        1000.0,
        100.0,
        1000.0,
        100.0,
        5.0,
    )
    assert config.sog.num_object_gaussians == 2000 and config.sog.num_neighbours == 64
    assert config.sog.sigma_color == 0.15 and config.sog.gamma == 1.75
    q = config.quadtree
    assert (q.max_depth, q.variance_threshold, q.min_cell, q.padding, q.min_valid_ratio) == (
        6,
        0.04,
        8,
        2,
        1e-6,
    )


def test_objective_config_defaults_equal_the_default_file():
    """One configuration layer: the objective's own defaults are the TOML's, field by field,
    and every ObjectiveConfig switch is reachable from the config file."""
    from grag_jax.objective import ObjectiveConfig
    from grag_jax.tracker import objective_config

    from_file = objective_config(load_config())
    assert from_file == ObjectiveConfig()
    # Each switch maps from TOML: changing it in the file changes the objective's config.
    changes = {
        "terms.visibility_gate": ("use_visibility_gate", "false"),
        "terms.knn_mode": ("knn_mode", "exact"),
        "terms.contour_grid": ("contour_grid", "16"),
        "terms.hand_contour_grid": ("hand_contour_grid", "16"),
        "terms.hand_outline": ("hand_outline", '"fan"'),
        "terms.contour_offset": ("contour_offset", "false"),
        "terms.contour_min_cell": ("contour_min_cell", "2.0"),
        "terms.depth_window": ("depth_window", "0.02"),
        "terms.self_occlusion": ("self_occlusion", "false"),
        "terms.occlusion_margin": ("occlusion_margin", "0.02"),
        "terms.depth_articulation": ("depth_articulation", "false"),
        "terms.contact_fraction": ("contact_fraction", "1.0"),
        "terms.exact_contact_distance": ("exact_contact_distance", "true"),
        "terms.frame_loop": ("frame_loop", "vmap"),
        "terms.frame_devices": ("frame_devices", "0"),
        "terms.depth_mode": ("depth_mode", "paper"),
        "terms.depth_rotation": ("depth_rotation", "true"),
        "terms.depth_scale_from_object": ("depth_scale_from_object", "false"),
        "terms.depth_slope": ("depth_slope", "false"),
        "terms.depth_coupling": ("depth_coupling", "false"),
        "terms.coupling_moves_object": ("coupling_moves_object", "true"),
        "terms.contact_moves_object": ("contact_moves_object", "true"),
        "terms.anisotropic": ("anisotropic", "true"),
        "terms.image_units": ("image_units", "pixels"),
        "sog.normalisation": ("sog_normalisation", "none"),
        "sog.facing": ("sog_facing", "false"),
        "sog.num_neighbours": ("num_neighbours", "32"),
        "terms.sog": ("use_sog", "false"),
    }
    for key, (field, value) in changes.items():
        changed = objective_config(load_config(overrides=[f"{key}={value}"]))
        assert getattr(changed, field) != getattr(from_file, field), key
    names = {f.name for f in dataclasses.fields(ObjectiveConfig)}
    reached = {field for field, _ in changes.values()} | {
        "use_silhouette",
        "use_depth",
        "use_joints2d",
        "use_contact",
        "use_smoothness",
    }
    assert names == reached


def test_every_field_has_a_docstring_in_the_default_file():
    text = open(load_config.__globals__["default_config_path"]()).read()
    for section in dataclasses.fields(GragConfig):
        assert f"[{section.name}]" in text
        for field in dataclasses.fields(getattr(GragConfig(), section.name)):
            assert f"\n{field.name} = " in text, field.name


def test_config_is_frozen_and_hashable():
    config = GragConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.window.steps = 3
    assert hash(config) == hash(GragConfig())


def test_overrides_are_typed():
    config = load_config(
        overrides=[
            "window.steps=50",
            "optimizer.solver=bfgs",
            "optimizer.object_scale_clamp=[0.5, 3]",
            "weights.sog=1",
        ]
    )
    assert config.window.steps == 50 and config.optimizer.solver == "bfgs"
    assert config.optimizer.object_scale_clamp == (0.5, 3.0)
    assert config.weights.sog == 1.0 and isinstance(config.weights.sog, float)
    assert config.replace(**{"terms.sog": False}).terms.sog is False


@pytest.mark.parametrize(
    "override, message",
    [
        ("window.stepz=3", "unknown key 'window.stepz'"),
        ("nosection.x=1", "unknown key 'nosection.x'"),
        ("window.steps=1.5", "'window.steps' expects int"),
        ("terms.sog=1", "'terms.sog' expects bool"),
        ("optimizer.solver=sgd", "'optimizer.solver' must be one of"),
        ("window.stride=9", "'window.stride' must be between"),
        ("optimizer.parallel_object_lr_factor=0", "'optimizer.parallel_object_lr_factor' must"),
        (
            "optimizer.parallel_object_scale_factor=-1",
            "'optimizer.parallel_object_scale_factor' must",
        ),
        ("optimizer.parallel_hand_lr_factor=0", "'optimizer.parallel_hand_lr_factor' must"),
        ("online.object_lr_factor=-1", "'online.object_lr_factor' must be a positive"),
        ("online.first_frame_solves=0", "'online.first_frame_solves' must be at least 1"),
        ("terms.depth_window=-0.01", "'terms.depth_window' must be at least 0"),
        ("terms.occlusion_margin=-0.01", "'terms.occlusion_margin' must be at least 0"),
        ("terms.frame_devices=-1", "'terms.frame_devices' must be at least 0"),
        ("terms.contour_min_cell=-1", "'terms.contour_min_cell' must be a number >= 0"),
        ("terms.depth_slope_clip=0", "'terms.depth_slope_clip' must be a positive number"),
        ("terms.contact_fraction=1.5", "'terms.contact_fraction' must be in [0, 1]"),
        ("optimizer.lr_schedule=step", "'optimizer.lr_schedule' must be one of"),
        ("sog.colour_space=hsv", "'sog.colour_space' must be one of"),
        ("weights.hand_articulation_smoothness=-1", "'weights.hand_articulation_smoothness' must"),
        ("weights.sog=inf", "'weights.sog' must be a finite number >= 0"),
        ("window.steps", "expected key=value"),
    ],
)
def test_bad_overrides_name_the_key(override, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("(", r"\(")):
        load_config(overrides=[override])


def test_bad_file_names_the_file_and_key(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[weights]\nsog = 'a lot'\n")
    with pytest.raises(ConfigError, match=r"bad.toml: key 'weights.sog' expects float"):
        load_config(path)
    path.write_text("[window]\nsize = 8\nwindow_size = 3\n")
    with pytest.raises(ConfigError, match="unknown key 'window.window_size'"):
        load_config(path)
    path.write_text("[window\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(path)
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "missing.toml")


def test_partial_file_keeps_defaults_and_toml_round_trips(tmp_path):
    path = tmp_path / "partial.toml"
    path.write_text("[window]\nsteps = 20\n")
    config = load_config(path)
    assert config.window.steps == 20 and config.weights == GragConfig().weights
    dumped = tmp_path / "dumped.toml"
    dumped.write_text(to_toml(config))
    assert load_config(dumped) == config


def test_presets_are_valid_partial_configs():
    """Every shipped preset loads (a file that sets a subset of keys; the rest keep the
    paper's defaults), ``default`` is the paper's config, ``fast`` takes half of its steps and
    ``fastest`` a quarter; an unknown name is one line."""
    from grag_jax.config import PRESETS, preset_path

    assert load_config(preset_path("default")) == GragConfig()
    fast = load_config(preset_path("fast"))
    assert fast.window.steps * 2 == GragConfig().window.steps
    assert load_config(preset_path("fastest")).window.steps * 4 == GragConfig().window.steps
    assert fast.optimizer.lr_object_rotation > GragConfig().optimizer.lr_object_rotation
    assert fast.weights == GragConfig().weights and fast.terms == GragConfig().terms
    assert set(PRESETS) == {p.stem for p in preset_path("default").parent.glob("*.toml")}
    with pytest.raises(ConfigError, match="unknown preset 'quick'"):
        preset_path("quick")


def test_objective_weight_defaults_equal_the_file():
    """`LossWeights()` (what the objective's own callers get) and the weights the tracker
    builds from configs/default.toml must not drift apart when a default changes."""
    from grag_jax.objective import LossWeights
    from grag_jax.tracker import loss_weights

    from_file, defaults = loss_weights(load_config()), LossWeights()
    names = [f.name for f in dataclasses.fields(LossWeights)]
    assert "joints2d" in names and "sigma_color" in names
    for name in names:
        assert float(getattr(from_file, name)) == float(getattr(defaults, name)), name
