"""What the README promises about the project's own tooling exists."""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def makefile_targets(text: str) -> set[str]:
    """Targets defined by a Makefile's rules (``name:`` at the start of a line, not ``:=``)."""
    return set(re.findall(r"^([A-Za-z0-9_.\-/$()]+)\s*:(?!=)", text, flags=re.M))


def make_commands(markdown: str) -> set[str]:
    """Targets of the ``make X`` commands a document gives: in inline code or in a code block."""
    found = set(re.findall(r"`make ([\w.\-]+)", markdown))
    for block in re.findall(r"^```[^\n]*\n(.*?)^```", markdown, flags=re.M | re.S):
        found |= set(re.findall(r"^\s*make ([\w.\-]+)", block, flags=re.M))
    return found


def test_the_parsers_see_targets_and_commands():
    assert makefile_targets("X := 1\n$(STAMP): a\ndemo: $(STAMP)\n\tcmd\n.PHONY: demo\n") == {
        "$(STAMP)",
        "demo",
        ".PHONY",
    }
    doc = "Run `make demo`, then make sense of it.\n```bash\nmake test   # all\n```\n"
    assert make_commands(doc) == {"demo", "test"}


def test_every_make_target_the_docs_name_exists():
    targets = makefile_targets((ROOT / "Makefile").read_text())
    named = {}
    for doc in DOCS:
        for target in make_commands(doc.read_text()):
            named.setdefault(target, []).append(doc.name)
    assert named, "the README names no make target"
    missing = {t: docs for t, docs in named.items() if t not in targets}
    assert not missing, f"make targets named in the docs but not in the Makefile: {missing}"


def test_every_make_target_runs_files_that_exist():
    """A recipe line ``$(BIN)/python path/to/script.py`` names a script of the repository."""
    text = (ROOT / "Makefile").read_text()
    scripts = re.findall(r"python\s+([\w./\-]+\.py)", text)
    assert scripts, "no script recipes found"
    for script in scripts:
        assert (ROOT / script).is_file(), f"Makefile runs {script}, which does not exist"


def test_bench_summary_parser_reads_reports_after_progress_lines():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import run_all
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    assert run_all.parse_report('{"a": 1}') == {"a": 1}
    assert run_all.parse_report('seq_a: {"x": 1}\n{\n  "b": [1, 2]\n}\n') == {"b": [1, 2]}
    for script, _, _ in run_all.QUICK.values():
        assert (ROOT / "benchmarks" / script).is_file()


def test_readme_names_the_association_the_tracker_uses():
    """The README's SoG section says which neighbour search the tracker runs by default."""
    from grag_jax.objective import ObjectiveConfig
    from grag_jax.objective._config import KNN_MODES

    readme = (ROOT / "README.md").read_text()
    default = ObjectiveConfig().knn_mode
    said = re.findall(r'the tracker.{0,500}?`terms\.knn_mode = "(\w+)"`', readme, flags=re.S)
    assert said == [default], f"README gives the tracker's knn_mode as {said}, code: {default}"
    others = [m for m in KNN_MODES if m != default]
    assert all(f'`terms.knn_mode = "{m}"`' in readme for m in others)


def test_architecture_names_every_package_and_only_files_that_exist():
    """docs/ARCHITECTURE.md has a row per package, and every file it points to is there."""
    text = (ROOT / "docs" / "ARCHITECTURE.md").read_text()
    packages = {p.name for p in (ROOT / "grag_jax").iterdir() if (p / "__init__.py").is_file()}
    rows = set(re.findall(r"^\| `(\w+)` \|", text, flags=re.M))
    assert rows == packages, f"table rows {sorted(rows)} vs packages {sorted(packages)}"
    paths = set(re.findall(r"`((?:grag_jax|tests|benchmarks|configs|docs)/[\w/.]+\.\w+)`", text))
    bare = re.findall(r"`(\w+)/(_?\w+\.py)`", text)  # `tracker/_models.py`: in the package
    paths |= {f"grag_jax/{pkg}/{name}" for pkg, name in bare if pkg in packages}
    assert len(paths) > 10
    # The example term's files are to be created; every other file must exist.
    to_create = ("foo", "_source")
    missing = sorted(
        p for p in paths if not any(w in p for w in to_create) and not (ROOT / p).is_file()
    )
    assert not missing, f"docs/ARCHITECTURE.md names files that do not exist: {missing}"
    assert "ARCHITECTURE.md" in (ROOT / "README.md").read_text()
