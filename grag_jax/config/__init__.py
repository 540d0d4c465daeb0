"""Typed, frozen configuration with the paper's Stage 3 hyperparameters as defaults."""

from ._config import (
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
    to_dict,
    to_toml,
)

__all__ = [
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
    "to_dict",
    "to_toml",
]
