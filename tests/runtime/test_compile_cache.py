"""The persistent compilation cache: where it lives, that a rerun hits it, that runs share it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from grag_jax.runtime import (
    COMPILE_CACHE_ENV,
    COMPILE_CACHE_MAX_MB_ENV,
    CompileCacheError,
    compile_cache_folder,
    use_compile_cache,
)

# A fresh process that turns the cache on in FOLDER, compiles one program and prints the
# folder the cache uses and the number of entries JAX reports as read from it.
_COMPILE = r"""
import logging, sys
import jax, jax.numpy as jnp
from grag_jax.runtime import use_compile_cache
hits = []
class Hits(logging.Handler):
    def emit(self, record):
        if "Persistent compilation cache hit" in record.getMessage():
            hits.append(record)
logging.getLogger("jax._src.compiler").addHandler(Hits())
logging.getLogger("jax._src.compiler").setLevel(logging.DEBUG)
folder = use_compile_cache(sys.argv[1])
f = jax.jit(lambda x: jnp.sin(x) @ jnp.cos(x).T + float(sys.argv[2]))
value = float(f(jnp.ones((8, 8)))[0, 0])
print(folder, len(hits), value)
"""


def _env(**extra: str) -> dict[str, str]:
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith("JAX_COMPILATION_CACHE") and k != COMPILE_CACHE_ENV
    }
    env.update(extra)
    return env


def _run(folder: Path, constant: float = 1.0) -> tuple[str, int]:
    done = subprocess.run(
        [sys.executable, "-c", _COMPILE, str(folder), str(constant)],
        env=_env(),
        capture_output=True,
        text=True,
        check=True,
    )
    assert "Error reading persistent compilation cache" not in done.stderr, done.stderr
    used, hits, _ = done.stdout.split()
    return used, int(hits)


def _entries(folder: Path) -> set[str]:
    return {p.name for p in folder.glob("*-cache")}


def test_folder_rules(tmp_path, monkeypatch):
    monkeypatch.delenv(COMPILE_CACHE_ENV, raising=False)
    assert compile_cache_folder(tmp_path / "given") == tmp_path / "given"
    for word in ("off", "OFF", "none", "0", "false"):
        assert compile_cache_folder(word) is None
    monkeypatch.setenv(COMPILE_CACHE_ENV, str(tmp_path / "env"))
    assert compile_cache_folder() == tmp_path / "env"
    # The argument wins over the environment.
    assert compile_cache_folder(tmp_path / "given") == tmp_path / "given"
    # An empty argument is no argument: the environment decides.
    assert compile_cache_folder("") == tmp_path / "env"
    monkeypatch.setenv(COMPILE_CACHE_ENV, "off")
    assert compile_cache_folder() is None


def test_default_folder_is_per_user(tmp_path):
    # In a fresh process: this one's JAX already has the suite's cache folder.
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            "from grag_jax.runtime import compile_cache_folder; print(compile_cache_folder())",
        ],
        env=_env(XDG_CACHE_HOME=str(tmp_path / "xdg")),
        capture_output=True,
        text=True,
        check=True,
    )
    assert Path(done.stdout.strip()) == tmp_path / "xdg" / "grag_jax" / "jax"


def test_bad_size_names_the_variable(monkeypatch, tmp_path):
    for text in ("lots", "-5", "0"):
        monkeypatch.setenv(COMPILE_CACHE_MAX_MB_ENV, text)
        with pytest.raises(CompileCacheError, match=COMPILE_CACHE_MAX_MB_ENV):
            use_compile_cache(tmp_path / "cache")


def test_unusable_folder_leaves_the_cache_off(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    assert use_compile_cache(blocker / "cache") is None


def test_rerun_loads_instead_of_compiling(tmp_path):
    cache = tmp_path / "cache"
    used, hits = _run(cache)
    assert Path(used) == cache and hits == 0
    first = _entries(cache)
    assert first, "the first run wrote no cache entry"
    used, hits = _run(cache)
    assert hits >= 1
    assert _entries(cache) == first  # nothing compiled anew
    # Another constant is another program: a miss, and one more entry.
    _run(cache, constant=2.0)
    assert len(_entries(cache)) > len(first)


def test_two_processes_share_one_folder(tmp_path):
    cache = tmp_path / "cache"
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _COMPILE, str(cache), "3.0"],
            env=_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    outputs = [p.communicate(timeout=300) for p in procs]
    for proc, (_out, err) in zip(procs, outputs, strict=True):
        assert proc.returncode == 0, err
        assert "Error" not in err, err
    values = {out.split()[2] for out, _ in outputs}
    assert len(values) == 1
    assert _entries(cache)
    assert _run(cache, constant=3.0)[1] >= 1


def test_jax_own_folder_is_used_as_jax_was_told(tmp_path):
    """A folder given to JAX itself is used unbounded (other programs write there without the
    access times eviction reads); the project's own folders are bounded."""
    script = (
        "import jax\n"
        "from grag_jax.runtime import use_compile_cache\n"
        "import sys\n"
        "folder = use_compile_cache(sys.argv[1] if len(sys.argv) > 1 else None)\n"
        "print(folder, jax.config.jax_compilation_cache_max_size)\n"
    )
    jax_dir = tmp_path / "jax_dir"
    env = _env(JAX_COMPILATION_CACHE_DIR=str(jax_dir))
    done = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
    )
    assert done.stdout.split() == [str(jax_dir), "-1"]
    own = tmp_path / "own"
    done = subprocess.run(
        [sys.executable, "-c", script, str(own)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    assert done.stdout.split() == [str(own), str(2048 * 2**20)]
