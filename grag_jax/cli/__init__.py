"""The ``grag-jax`` command line (also ``python -m grag_jax``)."""

from ._main import build_parser, main

__all__ = ["build_parser", "main"]
