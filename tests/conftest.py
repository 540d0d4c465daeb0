"""Test-wide settings: float64 everywhere, one compilation cache, the optional real assets."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

# The suite's time is mostly XLA compilation, and many tests compile the same programs: in
# this process through different Python closures (the cache key is the program, not the
# function), and again in the `grag-jax` subprocesses that the command-line tests start
# (they inherit the environment). One persistent cache for the whole run, in a fresh folder
# so that nothing carries over from another run or from the user's own cache.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _CACHE = tempfile.mkdtemp(prefix="grag-jax-test-compile-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _CACHE
    atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)
# The commands then use JAX's folder (grag_jax.runtime's rule 3), not a user's own setting.
os.environ.pop("GRAG_JAX_COMPILE_CACHE", None)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)

#: Real external assets (YCB scans, glTF hand, 3DGS PLYs) live beside the project, not in it.
SHARED_ASSETS = Path(__file__).resolve().parents[1].parent / "shared" / "assets"


@pytest.fixture(scope="session")
def shared_assets() -> Path:
    """The shared real-asset folder; skips the test when it is absent (a user's fresh clone)."""
    if not SHARED_ASSETS.is_dir():
        pytest.skip(f"real assets not found at {SHARED_ASSETS} (optional; see README)")
    return SHARED_ASSETS


def _write_mano_pkl(path: Path, model) -> Path:
    """An official-layout MANO file (plain arrays, no chumpy) holding ``model``'s geometry."""
    import pickle

    import numpy as np

    from grag_jax.hand import MANO_PARENTS

    kintree = np.array([[4294967295] + list(MANO_PARENTS[1:]), list(range(16))], np.int64)
    data = {
        "v_template": np.asarray(model.v_template),
        "shapedirs": np.asarray(model.shapedirs),
        "posedirs": np.asarray(model.posedirs),
        "J_regressor": np.asarray(model.j_regressor),
        "weights": np.asarray(model.weights),
        "kintree_table": kintree,
        "hands_components": np.asarray(model.hands_components),
        "hands_mean": np.asarray(model.hands_mean),
        "f": np.asarray(model.faces, np.uint32),
    }
    with open(path, "wb") as fh:
        pickle.dump(data, fh, protocol=2)
    return path


@pytest.fixture(scope="session")
def write_mano_pkl():
    """``write_mano_pkl(path, model)``: save a `HandModel` as an official-layout MANO .pkl."""
    return _write_mano_pkl
