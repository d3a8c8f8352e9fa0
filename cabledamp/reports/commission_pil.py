"""Processor in the loop for the commissioning: the generated folder's closed-loop harness
(plant and controller C, the I/O delay as designed) cross-built for a Cortex-M target and run
on QEMU, its trajectory against the x86 reference the folder carries (Python's loop)."""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

TOOLS = ("arm-none-eabi-gcc", "qemu-system-arm", "cmake", "ctest")
TARGETS = ("cortex-m7", "cortex-m4")  # the M7 with a double FPU, the M4F with a single one
_LINE = re.compile(r"^\d+: (\w+)\s+max \|C - Python\| = (\S+) \((\S+) of its largest")


@dataclass(frozen=True)
class PilResult:
    """The harness on the target: each signal's largest difference to the reference."""

    target: str
    passed: bool
    max_abs: dict[str, float]  # signal -> max |target - reference|
    max_rel: dict[str, float]  # over the signal's largest magnitude
    seconds: float


def missing_tools() -> list[str]:
    """The cross tools that are not on the PATH."""
    return [t for t in TOOLS if shutil.which(t) is None]


def default_target(precision: str) -> str:
    """The Cortex-M7 for a double folder, the M4F for a single one."""
    return "cortex-m4" if precision == "single" else "cortex-m7"


def _run(cmd: list[str], timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)


def run_pil(folder: Path, target: str, timeout: float = 600.0) -> PilResult:
    """Cross-build the harness of ``folder`` (its CMake and toolchain file) and run it on
    QEMU; raises RuntimeError with the tool's output when a build step fails."""
    t0 = time.perf_counter()
    folder = Path(folder).resolve()
    with tempfile.TemporaryDirectory(prefix="pil-") as tmp:
        build = Path(tmp) / "b"
        steps = [
            ["cmake", "-S", str(folder), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release",
             f"-DCMAKE_TOOLCHAIN_FILE={folder / 'arm-none-eabi.cmake'}",
             f"-DCABLEDAMP_ARM_CPU={target}"],
            ["cmake", "--build", str(build), "--target", "cabledamp_harness", "-j", "2"],
        ]  # fmt: skip
        for cmd in steps:
            proc = _run(cmd, timeout)
            if proc.returncode != 0:
                raise RuntimeError(f"{cmd[0]} failed: {(proc.stdout + proc.stderr)[-400:]}")
        test = ["ctest", "--test-dir", str(build), "-R", "cabledamp_closed_loop", "-V"]
        proc = _run([*test, "--timeout", str(int(timeout))], timeout)
    max_abs, max_rel = {}, {}
    for line in proc.stdout.splitlines():
        m = _LINE.match(line.strip())
        if m:
            max_abs[m.group(1)] = float(m.group(2))
            max_rel[m.group(1)] = float(m.group(3))
    passed = proc.returncode == 0 and "closed loop matches the reference" in proc.stdout
    return PilResult(target, passed, max_abs, max_rel, time.perf_counter() - t0)
