"""Handing the C heap's free memory back to the operating system between windows.

Compiling (or loading) the window program takes most of a gigabyte of native heap, which is
free again once the first window is solved. glibc's allocator keeps freed memory for reuse
and returns only the top of a heap, so the process went on holding the compile's peak for
the whole run: measured with `benchmarks/bench_memory.py --track` (160 x 120 windows),
1,657-1,719 MiB resident after every window of 50 and of 10,000 frames, against 673-728
MiB with a trim after the first solve. ``malloc_trim`` releases every free page of every
arena. Where the C library has none (macOS, Windows, musl) nothing is done.
"""

from __future__ import annotations

import ctypes
import functools
import math
import time
from collections.abc import Callable

__all__ = ["HeapTrimmer", "trim_heap"]


@functools.cache
def _malloc_trim() -> Callable[[int], int] | None:
    """glibc's ``malloc_trim``, or None where the C library lacks it."""
    try:
        # The symbols already loaded into the process, the C library among them (no search
        # for the library file); Windows has no such handle.
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError, TypeError):
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return trim


def trim_heap() -> bool:
    """Return the C heap's free pages to the operating system; True where that was possible.

    Thread-safe (the allocator locks each arena); a walk over the heap that took about 0.3 s
    right after a compile and tens of milliseconds later on, so callers space the calls out
    (`HeapTrimmer`).
    """
    trim = _malloc_trim()
    if trim is None:
        return False
    trim(0)
    return True


class HeapTrimmer:
    """Calls `trim_heap` at most once every ``interval_s`` seconds (the first call always).

    The tracker calls it after every window solve: the first call, after the compile, gives
    back the compiler's heap, and the later ones what the windows since have freed, at a
    cost of well under 1 % of the solve time (a trim takes up to a few tens of ms).
    """

    def __init__(self, interval_s: float = 30.0, *, clock: Callable[[], float] = time.monotonic):
        if not interval_s >= 0:
            raise ValueError(f"heap trim interval must be >= 0 seconds, got {interval_s}")
        self.interval_s = float(interval_s)
        self._clock = clock
        self._last = -math.inf

    def __call__(self) -> bool:
        """Trim when ``interval_s`` has passed since the last trim; True when it trimmed."""
        now = self._clock()
        if now - self._last < self.interval_s:
            return False
        self._last = now
        return trim_heap()
