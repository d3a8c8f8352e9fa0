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
