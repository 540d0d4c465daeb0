"""Checkpoints of finished windows, so an interrupted run resumes where it stopped.

Each finished window is one NPZ under ``OUT/checkpoints/`` written atomically, holding the
optimised parameters of its frames, the shared scales after it and its loss history. A
manifest records a fingerprint of the inputs and settings; checkpoints written under another
fingerprint are never mixed in.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np

from ..formats import read_npz, write_json, write_npz

__all__ = ["CheckpointStore", "fingerprint"]


def fingerprint(*parts: str) -> str:
    """A short stable hash of text parts (config TOML, meta.json, mode...)."""
    digest = hashlib.sha256()
    for part in parts:
        digest.update(part.encode())
        digest.update(b"\0")
    return digest.hexdigest()[:16]


class CheckpointStore:
    """Per-window checkpoints in one folder, tied to a fingerprint."""

    def __init__(self, folder: str | Path, key: str, *, restart: bool = False):
        self.folder = Path(folder)
        manifest = self.folder / "manifest.json"
        if restart and self.folder.exists():
            shutil.rmtree(self.folder)
        if manifest.is_file():
            stored = json.loads(manifest.read_text()).get("fingerprint")
            if stored != key:
                raise RuntimeError(
                    f"{self.folder}: checkpoints were written with other inputs or settings "
                    f"(fingerprint {stored}, now {key}); rerun with --restart to discard them"
                )
        self.folder.mkdir(parents=True, exist_ok=True)
        write_json(manifest, {"fingerprint": key})

    def path(self, index: int) -> Path:
        return self.folder / f"window_{index:05d}.npz"

    def has(self, index: int) -> bool:
        return self.path(index).is_file()

    def save(self, index: int, arrays: dict[str, np.ndarray]) -> None:
        write_npz(self.path(index), arrays)

    def load(self, index: int) -> dict[str, np.ndarray]:
        return read_npz(self.path(index))

    def finished(self) -> list[int]:
        return sorted(int(p.stem.split("_")[1]) for p in self.folder.glob("window_*.npz"))
