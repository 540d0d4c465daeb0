"""The ``--compile-cache`` option of the commands that compile JAX programs."""

from __future__ import annotations

import argparse

from ._errors import CliError


def add_compile_cache_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--compile-cache DIR|off`` (docs: README, "Compile once")."""
    parser.add_argument(
        "--compile-cache",
        metavar="DIR|off",
        default=None,
        help="folder of the persistent compilation cache, or 'off' (default: "
        "$GRAG_JAX_COMPILE_CACHE, else ~/.cache/grag_jax/jax): a rerun with the same shapes "
        "loads its compiled programs instead of compiling them again",
    )


def apply_compile_cache(args: argparse.Namespace) -> None:
    """Turn the cache on as ``args`` (and the environment) ask, before the first compile."""
    from ..runtime import CompileCacheError, use_compile_cache

    try:
        use_compile_cache(getattr(args, "compile_cache", None))
    except CompileCacheError as err:
        raise CliError(str(err)) from None
