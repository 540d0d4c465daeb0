"""Stored programs: traced once, loaded by later calls, never mixed up, never trusted broken."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import grag_jax.runtime._program_store as store
from grag_jax.runtime import (
    PROGRAM_DIR,
    PROGRAM_STORE_ENV,
    program_store_folder,
    stored_program_call,
)


class _Params(eqx.Module):
    weight: jax.Array
    offset: jax.Array
    power: int = eqx.field(static=True)


TRACED: list[int] = []


def _program(params: _Params, x: jax.Array, mode: str):
    TRACED.append(1)  # runs only while tracing
    y = params.weight * x**params.power + params.offset
    return (jnp.sum(y) if mode == "sum" else jnp.max(y)), y


def _args(power=2, mode="sum", n=5):
    params = _Params(jnp.arange(1.0, n + 1.0), jnp.full((n,), 0.5), power)
    return params, jnp.linspace(0.0, 1.0, n), mode


def _out_tree(args):
    return jax.tree.structure((0, args[1]))


@pytest.fixture
def folder(tmp_path, monkeypatch):
    monkeypatch.setattr(store, "program_store_folder", lambda: tmp_path)
    monkeypatch.setattr(store, "_LOADED", {})
    TRACED.clear()
    return tmp_path


def _direct(args):
    return jax.jit(_program, static_argnums=2)(*args)


def test_first_call_stores_later_calls_load_without_tracing(folder):
    args = _args()
    first = stored_program_call("demo", _program, args, _out_tree(args))
    assert len(TRACED) == 1
    files = list(folder.glob("demo-*.jaxexport"))
    assert len(files) == 1
    for got, want in zip(first, _direct(args), strict=True):
        np.testing.assert_array_equal(got, want)
    # A new process: nothing loaded yet, the file is read and the program is not traced.
    store._LOADED.clear()
    TRACED.clear()
    again = stored_program_call("demo", _program, args, _out_tree(args))
    assert TRACED == []
    for got, want in zip(again, first, strict=True):
        np.testing.assert_array_equal(got, want)
    # Other values, same shapes: the loaded program, no new file.
    other = (args[0], args[1] + 1.0, args[2])
    value, _ = stored_program_call("demo", _program, other, _out_tree(other))
    assert TRACED == []
    np.testing.assert_allclose(value, _direct(other)[0])
    assert len(list(folder.glob("*.jaxexport"))) == 1


def test_shapes_static_fields_and_settings_make_new_programs(folder):
    base = _args()
    for args in (base, _args(power=3), _args(mode="max"), _args(n=7)):
        out = stored_program_call("demo", _program, args, _out_tree(args))
        np.testing.assert_allclose(out[0], _direct(args)[0])
    assert len(list(folder.glob("*.jaxexport"))) == 4


def test_a_damaged_file_is_traced_again_and_replaced(folder):
    args = _args()
    stored_program_call("demo", _program, args, _out_tree(args))
    (path,) = folder.glob("*.jaxexport")
    path.write_bytes(b"half a program")
    store._LOADED.clear()
    TRACED.clear()
    out = stored_program_call("demo", _program, args, _out_tree(args))
    assert len(TRACED) == 1
    np.testing.assert_allclose(out[0], _direct(args)[0])
    assert store._read(path) is not None  # rewritten whole


def test_unstable_static_parts_are_never_stored(folder):
    # A function in the static part prints with its address: no stable key, plain jit.
    args = (*_args()[:2], lambda v: v)
    out = stored_program_call("demo", lambda p, x, f: (jnp.sum(f(x)), x), args, _out_tree(args))
    np.testing.assert_allclose(out[0], jnp.sum(args[1]))
    assert list(folder.glob("*.jaxexport")) == []


def test_unwritable_folder_only_means_tracing_again(tmp_path, monkeypatch):
    blocked = tmp_path / "file"
    blocked.write_text("a file where the folder would go")
    monkeypatch.setattr(store, "program_store_folder", lambda: blocked / PROGRAM_DIR)
    monkeypatch.setattr(store, "_LOADED", {})
    args = _args()
    out = stored_program_call("demo", _program, args, _out_tree(args))
    np.testing.assert_allclose(out[0], _direct(args)[0])
    assert not (blocked / PROGRAM_DIR).exists()


def test_folder_follows_the_compilation_cache(tmp_path, monkeypatch):
    before = (jax.config.jax_enable_compilation_cache, jax.config.jax_compilation_cache_dir)
    try:
        jax.config.update("jax_compilation_cache_dir", str(tmp_path))
        jax.config.update("jax_enable_compilation_cache", True)
        assert program_store_folder() == tmp_path / PROGRAM_DIR
        monkeypatch.setenv(PROGRAM_STORE_ENV, "off")  # the store alone off
        assert program_store_folder() is None
        monkeypatch.delenv(PROGRAM_STORE_ENV)
        jax.config.update("jax_enable_compilation_cache", False)
        assert program_store_folder() is None
    finally:
        jax.config.update("jax_enable_compilation_cache", before[0])
        jax.config.update("jax_compilation_cache_dir", before[1])


def test_an_edit_anywhere_in_the_source_changes_the_fingerprint(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    first = store._source_fingerprint(tmp_path).hexdigest()
    assert store._source_fingerprint(tmp_path).hexdigest() == first
    (tmp_path / "sub" / "b.py").write_text("y = 3\n")
    assert store._source_fingerprint(tmp_path).hexdigest() != first
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    (tmp_path / "sub" / "c.py").write_text("")
    assert store._source_fingerprint(tmp_path).hexdigest() != first


def test_the_store_keeps_the_most_recently_used_programs(tmp_path):
    import os

    for i in range(5):
        path = tmp_path / f"p{i}.jaxexport"
        path.write_bytes(b"x")
        os.utime(path, (1000 + i, 1000 + i))
    (tmp_path / "other.txt").write_text("not a program")
    store._prune(tmp_path, keep=3)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "other.txt",
        "p2.jaxexport",
        "p3.jaxexport",
        "p4.jaxexport",
    ]
