"""Checkpoints of finished windows, so an interrupted run resumes where it stopped.

Each finished window is one NPZ under ``OUT/checkpoints/`` written atomically, holding the
optimised parameters of its frames, the shared scales after it, its loss history and the
run's fingerprint. ``manifest.json`` records the fingerprint and, per input, the digest it
was computed from (`input_digests`: content hashes of the small files, sizes and modification
times of frames, masks and depth), so a resume with changed inputs or settings is refused
with the names of what changed, and checkpoints of another run are never mixed in.

``--restart`` removes only what this module wrote (the manifest, ``window_*.npz`` and their
temporary files); anything else in the folder is left alone.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np

from ..formats import FormatError, read_npz, write_json, write_npz

__all__ = [
    "CheckpointError",
    "CheckpointMismatchError",
    "CheckpointStore",
    "fingerprint",
    "input_digests",
]

MANIFEST_FILE = "manifest.json"
MANIFEST_FORMAT = "grag-jax-checkpoints"
MANIFEST_VERSION = 2
_WINDOW = re.compile(r"^window_\d{5}\.npz$")
# Temporary names of `formats.atomic_path`: ".<name>.<random>.tmp<suffix>".
_TEMP = re.compile(r"^\.(window_\d{5}\.npz|manifest\.json)\..+\.tmp\.(npz|json)$")
#: Arrays every checkpoint holds (besides the fingerprint).
CHECKPOINT_KEYS = (
    "object_R",
    "object_t",
    "hand_pose",
    "hand_global_orient",
    "hand_transl",
    "object_scale",
    "hand_scale",
    "depth_scale",
    "loss_history",
    "start",
)


class CheckpointError(RuntimeError):
    """A checkpoint folder that cannot be resumed from; the message says what to do."""


class CheckpointMismatchError(CheckpointError):
    """Checkpoints written with other inputs or settings (the message names which)."""


def fingerprint(*parts: str) -> str:
    """A short stable hash of text parts (config TOML, meta.json, mode...)."""
    digest = hashlib.sha256()
    for part in parts:
        digest.update(part.encode())
        digest.update(b"\0")
    return digest.hexdigest()[:16]


def _file_hash(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()[:16]


def _stat_digest(paths) -> str:
    """Names, sizes and modification times of files (cheap for long videos)."""
    digest = hashlib.sha256()
    for path in sorted(paths):
        st = path.stat()
        digest.update(f"{path.name}\0{st.st_size}\0{st.st_mtime_ns}\0".encode())
    return digest.hexdigest()[:16]


def input_digests(reader, config_toml: str, mode: str) -> dict[str, str]:
    """One digest per input that changes the result of tracking ``reader``'s sequence.

    Content hashes of ``meta.json``, ``init.npz``, ``cameras.npz``, ``joints2d.npz``,
    ``contact.json``, the Gaussian asset and the object mesh (when one is named); for the
    frames, masks and depth, which can be gigabytes, names, sizes and modification times.
    """
    from .. import formats as L

    root = Path(reader.root)
    meta = reader.meta
    out = {"config": fingerprint(config_toml), "mode": mode}
    files = [L.META_FILE, L.INIT_FILE, L.CAMERAS_FILE, L.JOINTS2D_FILE, L.CONTACT_FILE]
    files.append(L.GAUSSIANS_FILE)
    if meta.object_mesh is not None:
        files.append(meta.object_mesh)
    for name in files:
        path = root / name
        out[name] = _file_hash(path) if path.is_file() else "absent"
    folders = [L.RGB_DIR]
    if meta.mask_kind == "labels":
        folders.append(L.LABEL_DIR)
    else:
        # Every hand's masks (a two-hand folder has one folder per hand): a change to either
        # changes the run.
        folders.append(L.OBJECT_MASK_DIR)
        folders += [meta.hand_mask_folder(side) for side in meta.tracked_hands]
    for folder in folders:
        d = root / folder
        frames = [p for p in d.iterdir() if p.is_file()] if d.is_dir() else []
        out[folder + "/"] = _stat_digest(frames)
    depth = root / (L.DEPTH_FILE if meta.depth_kind == "depth" else L.POINTMAP_FILE)
    out[depth.name] = _stat_digest([depth]) if depth.is_file() else "absent"
    return out


def digests_key(digests: dict[str, str]) -> str:
    """The run's fingerprint: one hash of every input digest."""
    return fingerprint(*(f"{k}={v}" for k, v in sorted(digests.items())))


class CheckpointStore:
    """Per-window checkpoints in one folder, tied to a fingerprint.

    ``key`` is the fingerprint; ``inputs`` (optional) the per-input digests it was made of,
    stored so that a refusal can name what changed.
    """

    def __init__(
        self,
        folder: str | Path,
        key: str,
        *,
        restart: bool = False,
        inputs: dict[str, str] | None = None,
    ):
        self.folder = Path(folder)
        self.key = key
        self.inputs = dict(inputs or {})
        if restart:
            self.clear()
        else:
            self.remove_temporaries()
        manifest = self.folder / MANIFEST_FILE
        if manifest.exists():
            self._check_manifest(manifest)
        self.folder.mkdir(parents=True, exist_ok=True)
        write_json(
            manifest,
            {
                "format": MANIFEST_FORMAT,
                "version": MANIFEST_VERSION,
                "fingerprint": key,
                "inputs": self.inputs,
            },
        )

    def _check_manifest(self, manifest: Path) -> None:
        try:
            data = json.loads(manifest.read_text())
            stored = data.get("fingerprint")
        except (OSError, ValueError, AttributeError):
            raise CheckpointError(
                f"{manifest}: unreadable checkpoint manifest; rerun with --restart to "
                "discard the checkpoints (or use another --out)"
            ) from None
        if stored == self.key:
            return
        old = data.get("inputs") if isinstance(data.get("inputs"), dict) else None
        if old is not None and self.inputs:
            changed = [
                k for k in sorted(set(old) | set(self.inputs)) if old.get(k) != self.inputs.get(k)
            ]
            what = ", ".join(changed) if changed else "the inputs"
            detail = f"{what} changed since they were written"
        else:
            detail = "they were written by an earlier grag-jax version or other settings"
        raise CheckpointMismatchError(
            f"{self.folder}: checkpoints do not match this run ({detail}); rerun with "
            "--restart to discard them, or use another --out"
        )

    def clear(self) -> None:
        """Remove what this store wrote (manifest, windows, temporaries), nothing else."""
        if not self.folder.is_dir():
            return
        for path in self.folder.iterdir():
            if path.is_file() and (
                path.name == MANIFEST_FILE or _WINDOW.match(path.name) or _TEMP.match(path.name)
            ):
                path.unlink()

    def remove_temporaries(self) -> None:
        """Remove temporary files left by a write that was killed."""
        if self.folder.is_dir():
            for path in self.folder.iterdir():
                if path.is_file() and _TEMP.match(path.name):
                    path.unlink()

    def path(self, index: int) -> Path:
        return self.folder / f"window_{index:05d}.npz"

    def has(self, index: int) -> bool:
        return self.path(index).is_file()

    def save(self, index: int, arrays: dict[str, np.ndarray]) -> None:
        write_npz(self.path(index), {**arrays, "fingerprint": np.asarray(self.key)})

    def load(self, index: int) -> dict[str, np.ndarray]:
        """Window ``index``'s arrays; `CheckpointError` if unreadable or of another run."""
        path = self.path(index)
        try:
            arrays = read_npz(path)
        except FormatError as err:
            raise CheckpointError(f"{path}: unreadable checkpoint ({err})") from None
        missing = [k for k in CHECKPOINT_KEYS if k not in arrays]
        if missing:
            raise CheckpointError(f"{path}: incomplete checkpoint (missing {missing})")
        stored = str(arrays.pop("fingerprint", ""))
        if stored != self.key:
            raise CheckpointMismatchError(
                f"{path}: written by another run (fingerprint {stored or 'none'}, this run "
                f"{self.key}); rerun with --restart to discard the checkpoints"
            )
        return arrays

    def discard(self, index: int) -> None:
        self.path(index).unlink(missing_ok=True)

    def finished(self) -> list[int]:
        return sorted(int(p.stem.split("_")[1]) for p in self.folder.glob("window_*.npz"))
