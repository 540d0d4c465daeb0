"""A persistent JAX compilation cache for the viewer commands.

Posing the hands of a result is one jitted forward pass whose compilation takes seconds on a
CPU, most of a cold viewer start; with the compiled program cached on disk a later start skips
it. The cache lives under ``$XDG_CACHE_HOME/grag_jax/jax`` (``~/.cache`` by default) unless JAX
already has a cache directory (e.g. from ``JAX_COMPILATION_CACHE_DIR``).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["use_compile_cache"]


def use_compile_cache() -> Path | None:
    """Turn on JAX's persistent compilation cache; returns its folder (None if unavailable)."""
    import jax

    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    folder = base / "grag_jax" / "jax"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    # The hand forward pass compiles in about a second: cache it however small or quick.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
