"""Test-wide settings: float64 everywhere, and the optional shared real assets."""

from __future__ import annotations

from pathlib import Path

import jax
import pytest

jax.config.update("jax_enable_x64", True)

#: Real external assets (YCB scans, glTF hand, 3DGS PLYs) live beside the project, not in it.
SHARED_ASSETS = Path(__file__).resolve().parents[1].parent / "shared" / "assets"


@pytest.fixture(scope="session")
def shared_assets() -> Path:
    """The shared real-asset folder; skips the test when it is absent (a user's fresh clone)."""
    if not SHARED_ASSETS.is_dir():
        pytest.skip(f"real assets not found at {SHARED_ASSETS} (optional; see README)")
    return SHARED_ASSETS
