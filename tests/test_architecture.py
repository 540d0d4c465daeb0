"""Packages talk to each other through their public faces only.

Every module of ``grag_jax`` is parsed (not imported) and each of its imports resolved to an
absolute module name; importing ``grag_jax.<pkg>._private`` (or a name from it) from outside
``<pkg>`` is a violation: the caller should use what ``grag_jax.<pkg>`` exports, so that a
package's private modules can be reorganised without breaking another package.
"""

from __future__ import annotations

import ast
from pathlib import Path

import grag_jax

PACKAGE_ROOT = Path(grag_jax.__file__).resolve().parent

#: Known violations, as (importing module, private module imported). Each entry is a reason
#: to fix, not a permission: the list may only shrink.
ALLOWED: set[tuple[str, str]] = set()


def module_name(path: Path) -> tuple[str, bool]:
    """Dotted name of the module in ``path`` and whether it is a package ``__init__``."""
    parts = list(path.relative_to(PACKAGE_ROOT.parent).with_suffix("").parts)
    is_package = parts[-1] == "__init__"
    if is_package:
        parts = parts[:-1]
    return ".".join(parts), is_package


def imported_modules(source: str, name: str, is_package: bool) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in ``source``, module ``name``.

    ``from a import b`` yields both ``a`` and ``a.b`` (``b`` may be a module).
    """
    package = name.split(".") if is_package else name.split(".")[:-1]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.append((node.lineno, target))
            found += [(node.lineno, f"{target}.{alias.name}") for alias in node.names]
    return found


def private_reach_ins(source: str, name: str, is_package: bool) -> set[tuple[int, str]]:
    """(line, private module) of each import into another package's ``_private`` module."""
    parts = name.split(".")
    own = parts[1] if len(parts) > 2 or (is_package and len(parts) == 2) else None
    out = set()
    for line, target in imported_modules(source, name, is_package):
        t = target.split(".")
        if t[0] == "grag_jax" and len(t) >= 3 and t[1] != own and t[2].startswith("_"):
            out.add((line, ".".join(t[:3])))
    return out


def all_reach_ins() -> dict[tuple[str, str], list[str]]:
    """(module, private module) -> where, over every module of the package."""
    found: dict[tuple[str, str], list[str]] = {}
    for path in sorted(PACKAGE_ROOT.rglob("*.py")):
        name, is_package = module_name(path)
        for line, private in private_reach_ins(path.read_text(), name, is_package):
            rel = path.relative_to(PACKAGE_ROOT.parent)
            found.setdefault((name, private), []).append(f"{rel}:{line}")
    return found


def test_the_checker_sees_relative_absolute_and_module_imports():
    src = (
        "from ..objective._variables import window_parameters\n"
        "import grag_jax.synth._grasp\n"
        "from ..formats import _layout as L\n"
        "from ..formats import read_meta\n"
        "from ._solve import WindowTask\n"
        "from grag_jax.hand import posed_hand\n"
    )
    found = private_reach_ins(src, "grag_jax.tracker._track", False)
    assert found == {
        (1, "grag_jax.objective._variables"),
        (2, "grag_jax.synth._grasp"),
        (3, "grag_jax.formats._layout"),
    }
    # A package's own private modules are its business, from its __init__ too.
    assert not private_reach_ins("from ._model import HandModel\n", "grag_jax.hand", True)
    assert not private_reach_ins("from . import _model\n", "grag_jax.hand._sdf", False)
    assert private_reach_ins("from ..hand import _model\n", "grag_jax.sog", True) == {
        (1, "grag_jax.hand._model")
    }


def test_no_package_imports_another_packages_private_modules():
    found = all_reach_ins()
    new = {k: v for k, v in found.items() if k not in ALLOWED}
    assert not new, "imports of another package's private module (use its public face): " + str(new)


def test_the_allow_list_holds_only_violations_that_still_exist():
    stale = ALLOWED - set(all_reach_ins())
    assert not stale, f"fixed, remove from ALLOWED: {sorted(stale)}"


def dynamic_imports(source: str) -> list[int]:
    """Lines that call ``__import__`` (an import statement says the same, and tools see it)."""
    return [
        node.lineno
        for node in ast.walk(ast.parse(source))
        if isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name)
        and node.func.id == "__import__"
    ]


def test_imports_are_statements_not_dunder_import_calls():
    assert dynamic_imports('x = __import__("numpy").zeros(3)\nimport numpy\n') == [1]
    scripts = [*PACKAGE_ROOT.rglob("*.py"), *(PACKAGE_ROOT.parent / "benchmarks").glob("*.py")]
    found = [f"{p.name}:{line}" for p in scripts for line in dynamic_imports(p.read_text())]
    assert not found, f"__import__ calls: {found}"


def _public_packages():
    import importlib
    import pkgutil

    for info in pkgutil.iter_modules(grag_jax.__path__):
        if not info.name.startswith("_"):
            yield info.name, importlib.import_module(f"grag_jax.{info.name}")


def documented_constants(folder: Path) -> set[str]:
    """Module-level names of ``folder``'s modules assigned under a ``#:`` comment or followed
    by a string (the two ways Sphinx and readers take a constant's docstring)."""
    found = set()
    for path in folder.glob("*.py"):
        lines = path.read_text().splitlines()
        body = ast.parse("\n".join(lines)).body
        for i, node in enumerate(body):
            if isinstance(node, ast.Assign):
                names = [t.id for t in node.targets if isinstance(t, ast.Name)]
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                names = [node.target.id]
            else:
                continue
            comment = node.lineno > 1 and lines[node.lineno - 2].strip().startswith("#:")
            after = body[i + 1] if i + 1 < len(body) else None
            string = isinstance(after, ast.Expr) and isinstance(
                getattr(after, "value", None), ast.Constant
            )
            if comment or (string and isinstance(after.value.value, str)):
                found.update(names)
    return found


def undocumented_public_names(name: str, module) -> list[str]:
    """Names in ``module.__all__`` without a docstring of their own (a dataclass's generated
    signature does not count) or, for constants, without a ``#:`` comment."""
    import inspect

    constants = documented_constants(PACKAGE_ROOT / name)
    missing = []
    for public in module.__all__:
        obj = getattr(module, public)
        if inspect.isclass(obj) or inspect.isfunction(obj) or callable(obj):
            doc = (obj.__doc__ or "").strip()
            if not doc or doc.startswith(f"{public}(") or doc == (type(obj).__doc__ or "").strip():
                missing.append(public)
        elif public not in constants:
            missing.append(f"{public} (constant)")
    return missing


def test_the_docstring_check_sees_missing_ones(tmp_path):
    folder = tmp_path / "pkg"
    folder.mkdir()
    (folder / "_m.py").write_text('#: Said.\nA = 1\nB = 2\nC = 3\n"""Said after."""\n')
    assert documented_constants(folder) == {"A", "C"}


def test_every_public_name_has_a_docstring():
    missing = {}
    for name, module in _public_packages():
        assert hasattr(module, "__all__"), f"grag_jax.{name} has no __all__"
        assert (module.__doc__ or "").strip(), f"grag_jax.{name} has no docstring"
        if found := undocumented_public_names(name, module):
            missing[name] = found
    assert not missing, f"public names without a docstring: {missing}"
