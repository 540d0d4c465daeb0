"""Traced programs kept on disk, so that a rerun neither traces nor compiles them again.

The persistent compilation cache (`use_compile_cache`) saves XLA's compile, but its key is the
lowered program, so every new process still traces the Python objective first: for the
window solve of Stage 3 that is most of ten seconds on two cores, each run. A program stored
here is the traced and lowered program itself, serialised with `jax.export` (StableHLO); a
later process deserialises it (milliseconds) and its compile is a hit in the compilation
cache.

A stored program is found by a key that hashes everything the trace depends on: the
function's name; the source of every module of this package (any edit makes new keys); the
versions of JAX, jaxlib, equinox, optax, optimistix and numpy; the backend, device count and
float width; the tree structure, shapes and dtypes of the array arguments; and the
non-array parts of the arguments (static fields, configuration). Anything without a stable
text form (an object printed with its memory address) makes the key unstable, so such a call
is simply traced again, never mixed up. Files are written under a private name and renamed;
one that cannot be read is traced again and rewritten. The `MAX_PROGRAMS` most recently used
programs are kept.

Programs live in ``programs/`` inside the compilation cache's folder and only while that
cache is on, so ``--compile-cache off`` (or ``$GRAG_JAX_COMPILE_CACHE=off``) turns both off;
``$GRAG_JAX_PROGRAM_STORE=off`` turns off this store alone. The key knows the source files,
not the running process: code that replaces a function of the package at run time
(monkeypatching) must turn the store off.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import re
import uuid
from collections.abc import Callable
from pathlib import Path

__all__ = [
    "MAX_PROGRAMS",
    "PROGRAM_DIR",
    "PROGRAM_STORE_ENV",
    "program_store_folder",
    "stored_program_call",
]

#: The folder, inside the compilation cache's folder, that holds the stored programs.
PROGRAM_DIR = "programs"
#: Stored programs kept (most recently used first); older ones are deleted.
MAX_PROGRAMS = 64
#: Environment variable that turns the program store off (``off``) while the cache stays on.
PROGRAM_STORE_ENV = "GRAG_JAX_PROGRAM_STORE"
_OFF = frozenset({"off", "none", "0", "false", "no"})
# JAX settings that change what a trace produces (besides the float width).
_TRACE_FLAGS = (
    "jax_enable_x64",
    "jax_default_matmul_precision",
    "jax_numpy_dtype_promotion",
    "jax_numpy_rank_promotion",
    "jax_enable_checks",
    "jax_debug_nans",
    "jax_debug_infs",
)
_SUFFIX = ".jaxexport"
# An address in a repr (``<function f at 0x7f...>``) changes from process to process.
_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")
_LOADED: dict[str, Callable] = {}


def program_store_folder() -> Path | None:
    """The folder of stored programs, or ``None`` when the compilation cache is off."""
    import jax

    if os.environ.get(PROGRAM_STORE_ENV, "").strip().lower() in _OFF:
        return None
    if jax.config.jax_disable_jit or not jax.config.jax_enable_compilation_cache:
        return None
    folder = jax.config.jax_compilation_cache_dir
    return Path(folder) / PROGRAM_DIR if folder else None


def _source_fingerprint(package: Path) -> hashlib._Hash:
    """Hash of every Python file under ``package`` (names and bytes)."""
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        digest.update(path.relative_to(package).as_posix().encode())
        digest.update(path.read_bytes())
    return digest


@functools.cache
def _code_fingerprint() -> str:
    """Hash of this package's Python source and of the versions its programs depend on."""
    from importlib import metadata

    digest = _source_fingerprint(Path(__file__).resolve().parents[1])
    for dist in ("jax", "jaxlib", "equinox", "optax", "optimistix", "numpy"):
        try:
            digest.update(f"{dist}={metadata.version(dist)}".encode())
        except metadata.PackageNotFoundError:
            digest.update(f"{dist}=absent".encode())
    return digest.hexdigest()


def _key(name: str, leaves, treedef, static) -> str | None:
    """The stored program's key, or ``None`` when the static part has no stable text."""
    import jax

    text = repr((str(jax.tree.structure(static)), jax.tree.leaves(static)))
    if _ADDRESS.search(text) or _ADDRESS.search(str(treedef)):
        return None
    digest = hashlib.sha256()
    for part in (
        name,
        _code_fingerprint(),
        jax.default_backend(),
        str(len(jax.devices())),
        repr([getattr(jax.config, flag, None) for flag in _TRACE_FLAGS]),
        str(treedef),
        repr([(tuple(x.shape), str(x.dtype)) for x in leaves]),
        text,
    ):
        digest.update(part.encode())
        digest.update(b"\0")
    return digest.hexdigest()[:32]


def _read(path: Path):
    from jax import export

    try:
        exported = export.deserialize(bytearray(path.read_bytes()))
    except Exception:  # absent, truncated or from an incompatible writer: trace again
        return None
    with contextlib.suppress(OSError):
        os.utime(path)  # recently used: kept when the store is pruned
    return exported


def _prune(folder: Path, keep: int = MAX_PROGRAMS) -> None:
    """Keep the ``keep`` most recently used programs (every edit of the code makes new ones)."""
    try:
        files = sorted(folder.glob(f"*{_SUFFIX}"), key=lambda f: f.stat().st_mtime, reverse=True)
    except OSError:
        return
    for old in files[keep:]:
        with contextlib.suppress(OSError):
            old.unlink()


def _write(path: Path, exported) -> None:
    # Private name, then rename: a reader never sees half a program. A store that cannot be
    # written (read-only, full disk) only means the next process traces again.
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        blob = exported.serialize()
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(blob)
        os.replace(tmp, path)
    except (OSError, ImportError):
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        return
    _prune(path.parent)


def stored_program_call(name: str, fn: Callable, args: tuple, out_tree):
    """``fn(*args)`` through a stored program: traced in the first process, loaded after.

    ``fn`` is a pure function of ``args`` (pytrees of arrays and static parts, as
    `equinox.filter_jit` takes them); its output must have the tree structure ``out_tree``
    (a `jax.tree_util.PyTreeDef`), which the caller knows without tracing. Without a store
    folder (`program_store_folder`) or a stable key, this is ``filter_jit(fn)(*args)``.
    Within a process, a program is loaded once and then called like any jitted function (no
    retrace when only values change).
    """
    import equinox as eqx
    import jax

    arrays, static = eqx.partition(args, eqx.is_array)
    leaves, treedef = jax.tree.flatten(arrays)
    folder = program_store_folder()
    key = None if folder is None else _key(name, leaves, treedef, static)
    if key is None:
        return _plain(fn)(*args)
    call = _LOADED.get(key)
    if call is None:
        path = folder / f"{name}-{key}{_SUFFIX}"
        exported = _read(path)
        if exported is None:
            exported = _export(fn, leaves, treedef, static)
            _write(path, exported)
        call = jax.jit(exported.call)
        _LOADED[key] = call
    return jax.tree.unflatten(out_tree, call(*leaves))


@functools.cache
def _plain(fn: Callable) -> Callable:
    import equinox as eqx

    return eqx.filter_jit(fn)


def _export(fn: Callable, leaves, treedef, static):
    import equinox as eqx
    import jax
    from jax import export

    def flat(*array_leaves):
        out = fn(*eqx.combine(jax.tree.unflatten(treedef, array_leaves), static))
        return jax.tree.leaves(out)

    specs = [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in leaves]
    return export.export(jax.jit(flat))(*specs)
