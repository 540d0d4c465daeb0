"""The command line shared by the scripts that write altered copies of suite sequences
(`hide_hand.py`, `perturb_inputs.py`): where the suite is, where the copies go, which
entries, and the one-line errors for a folder that is not there."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def copy_parser(description: str) -> argparse.ArgumentParser:
    """A parser with ``--suite``, ``--out`` and ``--only``; each script adds its own flags."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--suite", required=True, help="folder with the suite's sequences")
    parser.add_argument("--out", required=True, help="folder for the copies")
    parser.add_argument("--only", nargs="*", default=None, help="suite entries to copy")
    return parser


def suite_entries(suite: Path, only: list[str] | None) -> list[str] | None:
    """The sequence folders to copy (``only`` or every one in ``suite``), or None after one
    line on stderr naming the folder that is missing or not a sequence."""
    if not suite.is_dir():
        print(f"{suite}: no such folder", file=sys.stderr)
        return None
    names = only or sorted(p.name for p in suite.iterdir() if (p / "meta.json").is_file())
    for name in names:
        if not (suite / name / "meta.json").is_file():
            print(f"{suite / name}: not a sequence folder (no meta.json)", file=sys.stderr)
            return None
    return names
