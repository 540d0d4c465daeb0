"""A tracker's output folder as a published unit: its file names, manifest and verification.

A run writes ``OUT/result.npz``, ``OUT/result.json``, ``OUT/config.toml`` (and optional
meshes) and publishes them together, listing every file with its size and SHA-256 in
``OUT/outputs.json``, written last (`grag_jax.tracker.publish_outputs`). A reader checks that
listing before trusting the files (`verify_outputs`), so a half-published folder is refused,
not read. Reading needs none of the tracker, so `evaluation.load_result` and the viewer
verify a folder without importing it. See docs/OUTPUT.md.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from ._io import read_json
from ._layout import RESULT_FILE

__all__ = [
    "CONFIG_FILE",
    "LOCK_FILE",
    "OUTPUTS_FORMAT",
    "OUTPUTS_MANIFEST",
    "SUMMARY_FILE",
    "OutputsIncompleteError",
    "file_sha256",
    "published_fingerprint",
    "verify_outputs",
]

#: A run's summary with timings and each window's status.
SUMMARY_FILE = "result.json"
#: The exact configuration a run used (TOML).
CONFIG_FILE = "config.toml"
#: The manifest of a published output folder, written last.
OUTPUTS_MANIFEST = "outputs.json"
#: The ``format`` value of every manifest.
OUTPUTS_FORMAT = "grag-jax-outputs"
#: The lock file a running tracker holds in its output folder.
LOCK_FILE = ".grag-jax.lock"


class OutputsIncompleteError(ValueError):
    """An output folder whose files do not match its manifest (an interrupted publication)."""


def file_sha256(path: str | Path) -> str:
    """The SHA-256 of a file's bytes, as hex (read in 1 MiB blocks)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def published_fingerprint(out: str | Path) -> str | None:
    """The fingerprint recorded by the outputs published in ``out`` (None: none)."""
    manifest = Path(out) / OUTPUTS_MANIFEST
    if not manifest.is_file():
        return None
    try:
        return read_json(manifest).get("fingerprint")
    except (ValueError, AttributeError):
        return None


def verify_outputs(out: str | Path, *, hashes: bool = True) -> None:
    """Raise `OutputsIncompleteError` unless ``out`` holds a complete, published set.

    A folder with a manifest must hold every listed file with its size (and SHA-256 with
    ``hashes``). A folder a tracker ran in (it has ``checkpoints/`` or the lock file) but no
    manifest was interrupted while publishing. Any other folder (a ``result.npz`` written by
    hand or by ``evaluation.save_result``) has nothing to verify.
    """
    out = Path(out)
    manifest = out / OUTPUTS_MANIFEST
    rerun = "rerun the same `grag-jax track` command to publish it again"
    if not manifest.is_file():
        if (out / "checkpoints").is_dir() or (out / LOCK_FILE).is_file():
            raise OutputsIncompleteError(
                f"{out}: no {OUTPUTS_MANIFEST}: the outputs are incomplete (a run was "
                f"interrupted, or is running); {rerun}"
            )
        return
    try:
        listing = read_json(manifest)["files"]
        items = list(listing.items())
    except (ValueError, KeyError, TypeError, AttributeError):
        raise OutputsIncompleteError(f"{manifest}: unreadable manifest; {rerun}") from None
    for name, entry in items:
        path = out / name
        if not path.is_file():
            raise OutputsIncompleteError(
                f"{path}: listed in {OUTPUTS_MANIFEST} but missing; {rerun}"
            )
        if path.stat().st_size != entry.get("bytes") or (
            hashes
            and name in (RESULT_FILE, SUMMARY_FILE, CONFIG_FILE)
            and file_sha256(path) != entry.get("sha256")
        ):
            raise OutputsIncompleteError(
                f"{path}: does not match {OUTPUTS_MANIFEST} (changed or from another run); {rerun}"
            )
