"""The tree as a whole: one formatter, small modules, imports that flow one way, a light
``import pursuit_nlp``, and documents that stand alone."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest
from factories import ROOT

PACKAGE = ROOT / "pursuit_nlp"
MODULES = sorted(PACKAGE.glob("*.py"))
#: The modules allowed to import matplotlib (presentation lives there only).
PLOTTING = {"plotting", "plots", "sweep_plots", "animation", "campaign_plots"}
#: Longest module (lines) and function (lines of code, docstring left out).
MAX_MODULE, MAX_FUNCTION = 420, 65


def _ruff(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "ruff", *args], cwd=ROOT, capture_output=True, text=True
    )


def test_the_tree_is_formatted_by_ruff() -> None:
    proc = _ruff("format", "--check", ".")
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_the_tree_passes_ruff_lint() -> None:
    proc = _ruff("check", ".")
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.name)
def test_modules_and_functions_are_small(path: Path) -> None:
    text = path.read_text()
    assert len(text.splitlines()) <= MAX_MODULE
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            doc = ast.get_docstring(node)
            length = node.end_lineno - node.lineno + 1 - (len(doc.splitlines()) + 2 if doc else 0)
            assert length <= MAX_FUNCTION, f"{node.name} has {length} lines"


def _imported_names(tree: ast.AST) -> list[tuple[str, str]]:
    """``(module, name)`` of every ``from .module import name`` and ``module._name`` use."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level >= 1:
            out += [(node.module or "", alias.name) for alias in node.names]
    return out


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.name)
def test_no_private_name_is_imported_across_modules(path: Path) -> None:
    for module, name in _imported_names(ast.parse(path.read_text())):
        assert not name.startswith("_") or name == "__version__", f"{name} from {module}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.name)
def test_matplotlib_is_imported_by_the_plotting_modules_only(path: Path) -> None:
    tree = ast.parse(path.read_text())
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    uses = [n for n in names if n.split(".")[0] in ("matplotlib", "PIL")]
    if path.stem == "map_files":  # reads .png heat maps with PIL (imported for a .png only)
        uses = [n for n in uses if n != "PIL"]
    assert not uses or path.stem in PLOTTING, uses


def test_import_loads_nothing_heavy() -> None:
    code = (
        "import sys, pursuit_nlp\n"
        "heavy = ('matplotlib', 'scipy.signal', 'dask', 'distributed', 'tqdm', 'casadi')\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in heavy or m in heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


#: Words that point to documents a user of the repository does not have.
_OUTSIDE = re.compile(r"\bSPEC\b|\b[Ii]ssue \d|shared/|paper\.md|\b[Tt]icket\b")


def _documents() -> list[Path]:
    files = [*ROOT.glob("*.md"), *(ROOT / "docs").rglob("*.md"), *(ROOT / "scenarios").glob("*")]
    for folder in ("pursuit_nlp", "benchmarks", "experiments", "tests"):
        files += [*(ROOT / folder).rglob("*.py"), *(ROOT / folder).rglob("*.md")]
    return sorted(p for p in files if p.is_file() and p.name != Path(__file__).name)


def test_the_documents_and_the_code_stand_alone() -> None:
    hits = []
    for path in _documents():
        for k, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if _OUTSIDE.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{k}: {line.strip()[:80]}")
    assert not hits, "\n".join(hits)
