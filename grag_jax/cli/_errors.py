"""The command line's one error path: anticipated failures as a few lines and an exit code.

Every failure a user can cause or meet (bad arguments, an invalid sequence, an unusable
output folder, a full disk, a refused resume, a locked OUT, a diverged window, Ctrl-C) is
turned into one or a few lines naming the file, the field and what to do, and a documented
exit code. Anything else is a bug in grag_jax: it is shown with its traceback. ``--debug``
shows the traceback of every failure.
"""

from __future__ import annotations

import errno

__all__ = [
    "EXIT_DIVERGED",
    "EXIT_FAILED",
    "EXIT_INTERNAL",
    "EXIT_INTERRUPTED",
    "EXIT_IO",
    "EXIT_OK",
    "EXIT_USAGE",
    "CliError",
    "explain",
]

EXIT_OK = 0
#: ``validate`` found problems; ``eval`` could not score some of the sequences.
EXIT_FAILED = 1
#: Usage and input errors: arguments, config, invalid sequence, refused resume, locked OUT.
EXIT_USAGE = 2
#: Reading or writing files failed (disk full, permission denied, read-only file system).
EXIT_IO = 3
#: The optimisation diverged (a non-finite window result); nothing non-finite was written.
EXIT_DIVERGED = 4
#: A bug in grag_jax (the traceback is printed).
EXIT_INTERNAL = 70
#: Interrupted (Ctrl-C / SIGINT; SIGTERM exits 143).
EXIT_INTERRUPTED = 130


class CliError(Exception):
    """An anticipated failure with its message (one or a few lines) and exit code."""

    def __init__(self, message: str, code: int = EXIT_USAGE):
        super().__init__(message)
        self.code = code


def _io_message(err: OSError) -> str:
    if err.errno is None:
        return str(err)
    # Writes through a file object raise without a file name; say what was being done.
    where = err.filename or "writing a file"
    if err.filename2:
        where = f"{err.filename} -> {err.filename2}"
    if err.errno == errno.ENOSPC or err.errno == errno.EDQUOT:
        return (
            f"{where}: no space left on the device; free some space and rerun the same "
            "command (finished windows are kept, nothing half-written was published)"
        )
    if err.errno in (errno.EACCES, errno.EPERM):
        return f"{where}: permission denied; choose a folder you can write (--out) or read"
    if err.errno == errno.EROFS:
        return f"{where}: read-only file system; choose another --out"
    if err.errno == errno.ENOTDIR:
        return f"{where}: a path component is a file, not a folder"
    if err.errno == errno.EEXIST:
        return f"{where}: exists and is not a folder"
    if err.errno == errno.ENOENT:
        return f"{where}: no such file or folder"
    return f"{where}: {err.strerror or err}"


def explain(err: BaseException) -> tuple[int, str] | None:
    """(exit code, message) of an anticipated failure, or None for a bug."""
    from ..config import ConfigError
    from ..formats import FormatError, OutputsIncompleteError, SequenceInvalidError

    if isinstance(err, CliError):
        return err.code, str(err)
    if isinstance(err, SequenceInvalidError | ConfigError | FormatError | OutputsIncompleteError):
        return EXIT_USAGE, str(err)
    # The tracker's anticipated failures (imported lazily: it pulls in JAX).
    import sys

    tracker = sys.modules.get("grag_jax.tracker")
    if tracker is not None:
        if isinstance(err, tracker.WindowDivergedError | tracker.NonFiniteResultError):
            return EXIT_DIVERGED, str(err)
        if isinstance(err, tracker.OutputLockedError | tracker.CheckpointError):
            return EXIT_USAGE, str(err)
    if isinstance(err, MemoryError):
        return EXIT_IO, "out of memory; use fewer sequences at once or a smaller --parallel-chunk"
    if isinstance(err, OSError):
        return EXIT_IO, _io_message(err)
    return None
