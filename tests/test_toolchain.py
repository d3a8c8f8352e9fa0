"""One C compiler lookup ($CC, then cc, gcc, clang) for every module that compiles."""

from __future__ import annotations

import os
import stat
from pathlib import Path

from cabledamp.core import toolchain


def _fake(folder: Path, name: str) -> Path:
    path = folder / name
    path.write_text("#!/bin/sh\nexit 0\n")
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


def test_cc_wins_then_cc_gcc_clang_in_order(tmp_path, monkeypatch):
    for name in ("gcc", "clang", "mycc"):
        _fake(tmp_path, name)
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("CC", raising=False)
    assert toolchain.find_compiler() == str(tmp_path / "gcc")  # no cc on this PATH
    _fake(tmp_path, "cc")
    assert toolchain.find_compiler() == str(tmp_path / "cc")
    monkeypatch.setenv("CC", "mycc")
    assert toolchain.find_compiler() == str(tmp_path / "mycc")
    monkeypatch.setenv("CC", "absent-cc")  # asked for, not found: no other one instead
    assert toolchain.find_compiler() is None
    assert "CC=absent-cc" in toolchain.no_compiler_message()


def test_no_compiler_at_all(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("CC", raising=False)
    assert toolchain.find_compiler() is None
    assert "cc, gcc or clang" in toolchain.no_compiler_message()


def test_every_compiling_module_uses_the_one_lookup():
    root = Path(__file__).resolve().parents[1]
    modules = [
        "cabledamp/numerics/compiled.py",
        "stands/independent_loop.py",
        "cabledamp/reports/codegen.py",
        "codegen/fmu_package.py",
    ]
    for rel in modules:
        text = (root / rel).read_text()
        assert "from cabledamp.core.toolchain import" in text, rel
        assert 'environ.get("CC"' not in text and 'which("cc")' not in text, rel
    assert os.path.basename(toolchain.__file__) == "toolchain.py"
