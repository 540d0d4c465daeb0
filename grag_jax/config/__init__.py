"""Typed, frozen configuration with the paper's Stage 3 hyperparameters as defaults."""

from ._config import (
    PRESETS,
    ConfigError,
    GragConfig,
    OnlineConfig,
    OptimizerConfig,
    QuadtreeConfig,
    SoGConfig,
    TermsConfig,
    WeightsConfig,
    WindowConfig,
    apply_overrides,
    default_config_path,
    load_config,
    preset_path,
    to_dict,
    to_toml,
)

__all__ = [
    "PRESETS",
    "ConfigError",
    "GragConfig",
    "OnlineConfig",
    "OptimizerConfig",
    "QuadtreeConfig",
    "SoGConfig",
    "TermsConfig",
    "WeightsConfig",
    "WindowConfig",
    "apply_overrides",
    "default_config_path",
    "load_config",
    "preset_path",
    "to_dict",
    "to_toml",
]
