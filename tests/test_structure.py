"""The shape of the sources, read from their syntax trees alone (nothing is imported).

Modules of at most 600 lines, functions of at most 100; a ``type: ignore`` only with its error
code and a reason after it; neither the package nor the tests import ``benchmarks/``; templates
of at most 400 lines, documentation pages of at most 300.
"""

from __future__ import annotations

import ast
import io
import os
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "cabledamp"
TESTS = ROOT / "tests"

MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 100

# "# type: ignore[code]  # reason": the narrowest code, then a comment that says why
_IGNORE = re.compile(r"type:\s*ignore\b(?P<rest>.*)")
_JUSTIFIED = re.compile(r"^\[[\w-]+(,\s*[\w-]+)*\]\s+#\s*\S")


def _sources(folder: Path) -> list[Path]:
    """Every .py file under folder; the symbolic links (cabledamp/derivation, cabledamp/codegen)
    are followed, which Path.rglob does not do before Python 3.13."""
    return sorted(
        Path(top, name)
        for top, _, names in os.walk(folder, followlinks=True)
        for name in names
        if name.endswith(".py")
    )


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def _is_benchmarks(module: str) -> bool:
    return module == "benchmarks" or module.startswith("benchmarks.")


def _benchmark_imports(path: Path) -> list[str]:
    """Imports of the benchmarks package, and calls that load from the benchmarks/ folder
    (``sys.path`` edits, ``importlib`` or ``runpy`` on a path or name naming it)."""
    found = []
    for node in ast.walk(_tree(path)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [node.module or ""] if node.level == 0 else []
        elif isinstance(node, ast.Call):
            call = ast.unparse(node.func)
            loads = call.endswith(("path.insert", "path.append", "path.extend")) or call in {
                "importlib.import_module",
                "import_module",
                "importlib.util.spec_from_file_location",
                "spec_from_file_location",
                "runpy.run_path",
                "run_path",
                "__import__",
            }
            names = ["benchmarks"] if loads and "benchmarks" in ast.unparse(node) else []
        else:
            continue
        found += [f"{_rel(path)}:{node.lineno}" for n in names if _is_benchmarks(n)]
    return found


def test_the_tree_is_found():
    found = {p.relative_to(PACKAGE).parts[0] for p in _sources(PACKAGE)}
    assert {"derivation", "codegen", "control", "commands", "reports"} <= found
    assert (TESTS / "conftest.py").exists()


def test_every_module_fits_in_600_lines():
    long = {
        _rel(p): n
        for p in _sources(PACKAGE)
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES
    }
    assert not long, f"modules over {MAX_MODULE_LINES} lines: {long}"


def test_every_function_fits_in_100_lines():
    long = []
    for path in _sources(PACKAGE):
        for node in ast.walk(_tree(path)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = (node.end_lineno or node.lineno) - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{_rel(path)}:{node.lineno} {node.name} ({n} lines)")
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: {long}"


def test_every_type_ignore_names_its_code_and_its_reason():
    bare = []
    for path in _sources(PACKAGE):
        text = path.read_text(encoding="utf-8")
        for tok in tokenize.generate_tokens(io.StringIO(text).readline):
            if tok.type != tokenize.COMMENT:
                continue
            m = _IGNORE.search(tok.string)
            if m and not _JUSTIFIED.match(m.group("rest")):
                bare.append(f"{_rel(path)}:{tok.start[0]}: {tok.string}")
    assert not bare, "write '# type: ignore[code]  # why the stub forces it':\n" + "\n".join(bare)


@pytest.mark.parametrize(
    ("comment", "justified"),
    [
        ("# type: ignore", False),
        ("# type: ignore[attr-defined]", False),
        ("# type: ignore  # scipy has no stubs", False),
        ("# type: ignore[attr-defined]  #", False),
        ("# type: ignore[attr-defined]  # scipy's OptimizeResult has no stubs for .x", True),
        ("# type: ignore[arg-type, call-overload]  # matplotlib kwargs", True),
    ],
)
def test_the_type_ignore_rule_itself(comment, justified):
    m = _IGNORE.search(comment)
    assert m is not None
    assert bool(_JUSTIFIED.match(m.group("rest"))) is justified


def test_the_package_does_not_import_benchmarks():
    found = [hit for p in _sources(PACKAGE) for hit in _benchmark_imports(p)]
    assert not found, f"cabledamp imports benchmarks/ at {found}"


def test_no_test_imports_benchmarks():
    found = [hit for p in _sources(TESTS) for hit in _benchmark_imports(p)]
    assert not found, f"tests import benchmarks/ at {found}"


@pytest.mark.parametrize(
    ("source", "hits"),
    [
        ("import benchmarks.bench_identify\n", 1),
        ("from benchmarks import common\n", 1),
        ("import sys\nsys.path.insert(0, str(ROOT / 'benchmarks'))\n", 1),
        ("import importlib\nimportlib.import_module('benchmarks.bench_faults')\n", 1),
        ("RESULTS = ROOT / 'benchmarks' / 'results'\n", 0),
        ("from . import benchmarks\n", 0),
    ],
)
def test_the_benchmark_import_rule_itself(tmp_path, source, hits):
    path = tmp_path / "probe.py"
    path.write_text(source, encoding="utf-8")
    assert len(_benchmark_imports(path)) == hits


MAX_TEMPLATE_LINES = 400
MAX_PAGE_LINES = 300


def test_every_template_fits_in_400_lines():
    long = {
        p.name: n
        for p in sorted((ROOT / "templates").glob("*.j2"))
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_TEMPLATE_LINES
    }
    assert long == {}


def test_every_docs_page_fits_in_300_lines():
    long = {
        p.name: n
        for p in sorted((ROOT / "docs").glob("*.md"))
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_PAGE_LINES
    }
    assert long == {}
