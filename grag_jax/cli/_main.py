"""Entry point of ``grag-jax``: one argparse parser, one module per subcommand.

Each module ``grag_jax.cli._<name>`` exposes ``register(subparsers)``, which adds its parser
and sets ``func`` to a callable taking the parsed arguments and returning an exit code.
Subcommand modules import their heavy dependencies (JAX, OpenCV) inside ``run`` so that
``grag-jax --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from .. import __version__

#: Subcommand modules, in the order ``--help`` lists them.
_SUBCOMMANDS: tuple[str, ...] = (
    "_demo",
    "_validate",
    "_info",
    "_track",
    "_sog",
    "_synth",
    "_eval",
    "_import",
    "_hand",
    "_view",
    "_video",
)


def build_parser() -> argparse.ArgumentParser:
    """The full parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="grag-jax",
        description=(
            "Fast, differentiable hand-object tracking from monocular video with "
            "Sum-of-Gaussians (GraG Stage 3) in JAX."
        ),
    )
    parser.add_argument("--version", action="version", version=f"grag-jax {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _SUBCOMMANDS:
        importlib.import_module(f"{__package__}.{name}").register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen subcommand; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
