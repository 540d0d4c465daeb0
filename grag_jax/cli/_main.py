"""Entry point of ``grag-jax``: one argparse parser, one module per subcommand.

Each module ``grag_jax.cli._<name>`` exposes ``register(subparsers)``, which adds its parser
and sets ``func`` to a callable taking the parsed arguments and returning an exit code.
Subcommand modules import their heavy dependencies (JAX, OpenCV) inside ``run`` so that
``grag-jax --help`` stays fast. `main` is the one place failures become messages and exit
codes (see ``_errors``): 2 usage and input errors, 3 I/O errors, 4 a diverged optimisation,
130 interrupted, 70 a bug (with its traceback); ``--debug`` shows every traceback.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import traceback
from collections.abc import Sequence

from .. import __version__
from ._errors import EXIT_INTERNAL, EXIT_INTERRUPTED, explain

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
    parser.add_argument(
        "--debug",
        action="store_true",
        help="show the Python traceback of any failure (by default only of bugs)",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _SUBCOMMANDS:
        importlib.import_module(f"{__package__}.{name}").register(subparsers)
    return parser


class _Terminated(Exception):
    """SIGTERM, raised in the main thread so that cleanup runs as for Ctrl-C."""


def _on_sigterm(signum, frame):  # pragma: no cover - exercised by the fault corpus
    raise _Terminated()


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen subcommand; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    debug = bool(getattr(args, "debug", False))
    previous = None
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread (tests, embedding): leave signals alone
        previous = None
    try:
        return int(args.func(args) or 0)
    except (KeyboardInterrupt, _Terminated) as err:
        if debug:
            raise
        hint = getattr(args, "resume_hint", None)
        print(
            f"\ninterrupted{'; ' + hint if hint else ''}",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED if isinstance(err, KeyboardInterrupt) else 143
    except Exception as err:
        if debug:
            raise
        known = explain(err)
        if known is None:
            traceback.print_exc()
            print(
                f"grag-jax {args.command}: internal error ({type(err).__name__}); this is a "
                "bug in grag_jax, please report it with the traceback above",
                file=sys.stderr,
            )
            return EXIT_INTERNAL
        code, message = known
        print(f"error: {message}", file=sys.stderr)
        return code
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
