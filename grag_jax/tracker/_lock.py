"""An advisory lock on an output folder, held for the whole run.

Two runs writing the same OUT would delete each other's checkpoints and mix their outputs, so
a run takes ``OUT/.grag-jax.lock`` with ``flock`` (exclusive, non-blocking) and keeps it until
it ends. The kernel drops the lock when the process dies, however it dies, so a lock is never
stale in the kernel's sense; the file also records who holds it (pid, host, start time,
command), which names the holder when a second run is refused and tells a new run that the
previous holder ended without releasing it (killed) — its record is then simply replaced.

Locks are reference-counted within a process: the command line and the trackers it creates
take the same folder's lock, and it is released when the last of them lets go.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import threading
import time
from pathlib import Path

from ..formats import LOCK_FILE

__all__ = ["OutputLock", "OutputLockedError"]

try:  # POSIX; elsewhere the lock degrades to the holder record alone.
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None


class OutputLockedError(RuntimeError):
    """Another live run holds the output folder's lock; the message names it."""


_HELD: dict[str, tuple[OutputLock, int]] = {}
_GUARD = threading.Lock()


def _describe(record: dict) -> str:
    started = record.get("started")
    when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(started)) if started else "?"
    return (
        f"pid {record.get('pid', '?')} on {record.get('host', '?')}, started {when}: "
        f"{record.get('command', '?')}"
    )


class OutputLock:
    """The lock on one output folder; use `acquire` / `release` (or as a context manager)."""

    def __init__(self, folder: Path, fd: int, previous: dict | None):
        self.folder = folder
        self._fd = fd
        #: The holder record left by a run that ended without releasing the lock, if any.
        self.stale_holder = previous

    @classmethod
    def acquire(cls, folder: str | Path) -> OutputLock:
        """Take the lock of ``folder`` (created if needed) or raise `OutputLockedError`."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        key = str(folder.resolve())
        with _GUARD:
            if key in _HELD:
                lock, count = _HELD[key]
                _HELD[key] = (lock, count + 1)
                return lock
            path = folder / LOCK_FILE
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                if fcntl is not None:
                    try:
                        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    except BlockingIOError:
                        holder = _read_record(fd)
                        raise OutputLockedError(
                            f"{folder}: in use by another grag-jax run "
                            f"({_describe(holder) if holder else 'holder unknown'}); wait for "
                            "it to finish, or choose another --out"
                        ) from None
                previous = _read_record(fd)
                record = {
                    "pid": os.getpid(),
                    "host": socket.gethostname(),
                    "started": time.time(),
                    "command": " ".join(["grag-jax", *sys.argv[1:]])[:500],
                }
                os.ftruncate(fd, 0)
                os.pwrite(fd, json.dumps(record).encode(), 0)
            except BaseException:
                os.close(fd)
                raise
            lock = cls(folder, fd, previous)
            _HELD[key] = (lock, 1)
            return lock

    def release(self) -> None:
        """Let go (the file stays, emptied: an empty record means cleanly released)."""
        key = str(self.folder.resolve())
        with _GUARD:
            held = _HELD.get(key)
            if held is None or held[0] is not self:
                return
            lock, count = held
            if count > 1:
                _HELD[key] = (lock, count - 1)
                return
            del _HELD[key]
            try:
                os.ftruncate(self._fd, 0)
            except OSError:
                pass
            os.close(self._fd)  # closing the descriptor drops the flock

    def __enter__(self) -> OutputLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _read_record(fd: int) -> dict | None:
    try:
        data = os.pread(fd, 4096, 0)
        record = json.loads(data.decode()) if data.strip() else None
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None
