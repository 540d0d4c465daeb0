"""JAX's persistent compilation cache, shared by every ``grag-jax`` command of a user.

On two CPU cores the window program of Stage 3 compiles for longer than it runs on a short
clip; XLA's compiled executables depend only on the program (shapes, dtypes, switches and
iteration counts, the device kind and the JAX version), not on the values, so a rerun of the
same shapes can load them from disk instead of compiling again.

Where the cache lives, first match wins:

1. the ``folder`` argument (``grag-jax track --compile-cache DIR``);
2. ``$GRAG_JAX_COMPILE_CACHE`` (a folder, or ``off``);
3. a folder JAX was already given (``JAX_COMPILATION_CACHE_DIR``);
4. ``$XDG_CACHE_HOME/grag_jax/jax`` (``~/.cache/grag_jax/jax`` by default).

``off`` (or ``none``, ``0``, ``false``) turns it off. Under rules 1, 2 and 4 the cache is
bounded (``$GRAG_JAX_COMPILE_CACHE_MAX_MB``, default 2048 MiB, least recently used entries
evicted) and every read and write holds a file lock in the folder, so two processes sharing it
(two ``track`` runs, a viewer beside a run) neither read half-written entries nor evict under
each other; JAX's own folder (rule 3) is used as JAX was told to use it. An entry that cannot
be read is compiled again (JAX warns); results never depend on the cache.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = [
    "COMPILE_CACHE_ENV",
    "COMPILE_CACHE_MAX_MB_ENV",
    "CompileCacheError",
    "compile_cache_folder",
    "use_compile_cache",
]

#: Environment variable naming the cache folder (or ``off``).
COMPILE_CACHE_ENV = "GRAG_JAX_COMPILE_CACHE"
#: Environment variable bounding the cache's size in MiB.
COMPILE_CACHE_MAX_MB_ENV = "GRAG_JAX_COMPILE_CACHE_MAX_MB"
_DEFAULT_MAX_MB = 2048
_OFF = frozenset({"off", "none", "0", "false", "no"})


class CompileCacheError(ValueError):
    """A cache setting that cannot be used (names the setting and what was expected)."""


def compile_cache_folder(folder: str | os.PathLike | None = None) -> Path | None:
    """The folder the cache would use under the rules above; ``None`` when it is off."""
    return _resolve(folder)[0]


def _resolve(folder) -> tuple[Path | None, bool]:
    """(folder, whether it is JAX's own setting) under the rules of the module docstring."""
    import jax

    if folder is None or not str(folder).strip():  # an empty setting means "not set"
        folder = os.environ.get(COMPILE_CACHE_ENV, "").strip() or None
    if folder is not None:
        text = str(folder).strip()
        return (None if text.lower() in _OFF else Path(text).expanduser()), False
    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current), True
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "grag_jax" / "jax", False


def _max_bytes() -> int:
    text = os.environ.get(COMPILE_CACHE_MAX_MB_ENV)
    if text is None:
        return _DEFAULT_MAX_MB * 2**20
    try:
        mib = float(text)
    except ValueError:
        mib = -1.0
    if not mib > 0:
        raise CompileCacheError(
            f"${COMPILE_CACHE_MAX_MB_ENV}={text!r}: expected a positive number of MiB"
        )
    return int(mib * 2**20)


def use_compile_cache(folder: str | os.PathLike | None = None) -> Path | None:
    """Turn on the persistent compilation cache; returns its folder (``None``: off or unusable).

    Call it before the first compilation. A folder that cannot be created or written leaves
    the cache off (the run only compiles as if it had none), so a read-only home never stops
    a run. Every program is cached however quickly it compiled: on two cores even the small
    host-side programs add up to seconds per run.
    """
    import jax

    target, jax_own = _resolve(folder)
    max_bytes = _max_bytes()
    if target is None:
        jax.config.update("jax_enable_compilation_cache", False)
        return None
    try:
        target.mkdir(parents=True, exist_ok=True)
        probe = target / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError:
        return None
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_compilation_cache_dir", str(target))
    if not jax_own:
        # A bounded cache is also a locked one (JAX takes a file lock around every access).
        # A folder that JAX was given is left unbounded as it was set: other programs
        # write there without the access times that eviction reads.
        jax.config.update("jax_compilation_cache_max_size", max_bytes)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return target
