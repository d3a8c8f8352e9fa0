"""The controller-only library of the generated folder: it links without the plant."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

GENERATED = Path(__file__).resolve().parent.parent / "generated"

pytestmark = pytest.mark.skipif(
    shutil.which("make") is None or shutil.which("nm") is None or shutil.which("cc") is None,
    reason="needs make, cc and nm",
)


def test_controller_library_has_no_plant_and_no_trigonometry(tmp_path: Path) -> None:
    subprocess.run(
        ["make", "-s", "-C", str(GENERATED), f"O={tmp_path}", "controller"],
        check=True,
        capture_output=True,
    )
    lib = tmp_path / "libcabledamp_controller.a"
    symbols = subprocess.run(["nm", str(lib)], check=True, capture_output=True, text=True).stdout
    names = {line.split()[-1] for line in symbols.splitlines() if len(line.split()) >= 2}
    assert "cabledamp_controller_step" in names
    assert {"cabledamp_controller_start", "cabledamp_controller_fault_reset"} <= names
    assert not [n for n in names if "plant" in n or n in ("cabledamp_loop_step", "cabledamp_x0")]
    trig = re.compile(r"^_?(a?sin|a?cos|a?tan|atan2|sinh|cosh|tanh)f?$")
    assert not [n for n in names if trig.match(n)]


def test_the_header_states_the_measured_stack_of_benchmarks_results() -> None:
    """The stack figures of cabledamp_controller.h are those of benchmarks/results/targets.md."""
    from cabledamp.codegen.controller_api import MEASURED_STACK

    table = (GENERATED.parent / "benchmarks" / "results" / "targets.md").read_text()
    rows = re.findall(r"^\| ([^|,]+), (double|single) \| [\d,]+ \| ([\d,]+) \|", table, re.M)
    measured = {(t.strip(), p): int(b.replace(",", "")) for t, p, b in rows}
    assert measured == {(t, p): b for t, p, b in MEASURED_STACK}
    header = (GENERATED / "cabledamp_controller.h").read_text()
    for target, precision, stack in MEASURED_STACK:
        assert f" *   {target}, {precision}: {stack} B" in header
