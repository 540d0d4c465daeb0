"""The C heap's free memory handed back between windows (`grag_jax.runtime.trim_heap`)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from grag_jax.runtime import HeapTrimmer, _heap, trim_heap

_STATM = Path("/proc/self/statm")


def _resident_mib() -> float:
    return int(_STATM.read_text().split()[1]) * 4096 / 2**20


@pytest.mark.skipif(
    not sys.platform.startswith("linux") or _heap._malloc_trim() is None or not _STATM.exists(),
    reason="needs glibc's malloc_trim and /proc (Linux)",
)
def test_trim_gives_back_memory_that_free_keeps():
    # 2,000 blocks of 100 kB come from the heap (below glibc's mmap threshold); freeing all
    # but the last leaves them free in the middle of the heap, where free() keeps them.
    blocks = [np.ones(100_000 // 8) for _ in range(2000)]
    del blocks[:-1]
    kept = _resident_mib()
    assert trim_heap() is True
    released = kept - _resident_mib()
    assert released > 100.0, f"trim released {released:.1f} MiB of about 190 MiB free"
    assert float(blocks[0].sum()) == 100_000 // 8  # the live block is untouched


def test_trimmer_trims_first_then_at_most_once_per_interval(monkeypatch):
    calls = []
    monkeypatch.setattr(_heap, "trim_heap", lambda: calls.append(1) or True)
    now = [100.0]
    trimmer = HeapTrimmer(30.0, clock=lambda: now[0])
    assert trimmer() is True  # the first call: right after the compile
    for t in (101.0, 110.0, 129.9):
        now[0] = t
        assert trimmer() is False
    now[0] = 130.0
    assert trimmer() is True
    now[0] = 131.0
    assert trimmer() is False
    assert len(calls) == 2


def test_trimmer_reports_a_library_without_trim(monkeypatch):
    monkeypatch.setattr(_heap, "_malloc_trim", lambda: None)
    assert trim_heap() is False
    assert HeapTrimmer(0.0)() is False


@pytest.mark.parametrize("interval", [-1.0, float("nan")])
def test_trimmer_rejects_a_bad_interval(interval):
    with pytest.raises(ValueError, match="heap trim interval"):
        HeapTrimmer(interval)
