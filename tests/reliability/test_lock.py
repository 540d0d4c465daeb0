"""The advisory lock on OUT: a second run is refused naming the holder; stale locks are taken."""

import json
import subprocess
import sys

from grag_jax.formats import LOCK_FILE
from grag_jax.tracker import OutputLock

_TRY = """
import sys
from grag_jax.tracker import OutputLock, OutputLockedError
try:
    OutputLock.acquire(sys.argv[1])
except OutputLockedError as err:
    print(err)
    sys.exit(3)
"""


def test_a_second_process_is_refused_naming_the_holder(tmp_path):
    lock = OutputLock.acquire(tmp_path / "out")
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _TRY, str(tmp_path / "out")], capture_output=True, text=True
        )
        assert proc.returncode == 3, proc.stderr
        import os

        assert f"pid {os.getpid()}" in proc.stdout and "another --out" in proc.stdout
    finally:
        lock.release()
    proc = subprocess.run([sys.executable, "-c", _TRY, str(tmp_path / "out")], capture_output=True)
    assert proc.returncode == 0  # released: free again


def test_a_dead_holders_record_is_detected_and_replaced(tmp_path):
    (tmp_path / LOCK_FILE).write_text(json.dumps({"pid": 999999, "host": "h", "started": 0}))
    lock = OutputLock.acquire(tmp_path)
    try:
        assert lock.stale_holder["pid"] == 999999
        assert json.loads((tmp_path / LOCK_FILE).read_text())["pid"] != 999999
    finally:
        lock.release()
    assert (tmp_path / LOCK_FILE).read_text() == ""  # a clean release empties the record
    again = OutputLock.acquire(tmp_path)
    assert again.stale_holder is None
    again.release()


def test_the_lock_is_reentrant_within_a_process(tmp_path):
    a = OutputLock.acquire(tmp_path)
    b = OutputLock.acquire(tmp_path)
    assert a is b
    b.release()  # `a` still holds it: other processes are still refused
    held = subprocess.run([sys.executable, "-c", _TRY, str(tmp_path)], capture_output=True)
    a.release()
    assert held.returncode == 3
