"""The controller on its targets: code size, stack and instructions per step.

Run: .venv/bin/python benchmarks/bench_targets.py
Needs arm-none-eabi-gcc with newlib, qemu-system-arm and valgrind.  Generates a double and a
single folder of the bundled defaults into a temporary folder and writes
benchmarks/results/targets.md (docs/embedded.md quotes the table) with, per target:

* .text: arm-none-eabi-size (size on x86-64) of controller.o plus the controller's functions
  of cabledamp_controller.o (cabledamp_controller_init, cabledamp_controller_update, by nm -S), -O2;
* stack: -fstack-usage of cabledamp_controller_update plus what it calls (the CasADi step
  and its body), the deepest chain of the step;
* instructions per step: on QEMU (mps2-an386 for the M4F, mps2-an500 for the M7) with
  -icount shift=0, where the virtual clock advances exactly one tick of 2^0 ns per guest
  instruction.  A driver reads SysTick (the CPU clock) around a calibration loop of a known
  instruction count (2 instructions per iteration), around N controller steps and around the
  same loop without the step; instructions per step = (steps - empty loop) / calibration x
  calibration instructions / N.  Deterministic: the same binary gives the same count.  On
  x86-64: valgrind's callgrind, instructions executed in cabledamp_controller_update over N
  steps / N.
The measurements y are the operating point plus a small deterministic motion (valid samples:
the usual path through the fault tests).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import results_file

from cabledamp.codegen.generate import generate
from cabledamp.codegen.sources import Options
from cabledamp.derivation.parameters import load_params

N_STEPS = 1000
N_CAL = 200000
CPU = {
    "m4f": ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"],
    "m7": ["-mcpu=cortex-m7", "-mthumb", "-mfpu=fpv5-d16", "-mfloat-abi=hard"],
}
MACHINE = {"m4f": "mps2-an386", "m7": "mps2-an500"}
TARGETS = [  # (label, cpu or None for the host, precision)
    ("x86-64, double", None, "double"),
    ("Cortex-M4F, single", "m4f", "single"),
    ("Cortex-M4F, double", "m4f", "double"),
    ("Cortex-M7, double", "m7", "double"),
]
CONTROLLER_API = ("cabledamp_controller_init", "cabledamp_controller_update")
# the update, the CasADi step and its body (CASADI_PREFIX(f0): the prefix's name for it)
STEP_CHAIN = ("cabledamp_controller_update", "cabledamp_controller_step", "cabledamp_controller_f0")

DRIVER = r"""
#include <stdint.h>
#include <stdio.h>
#include "cabledamp.h"

#ifdef CABLEDAMP_BENCH_SYSTICK
#define SYST_CSR (*(volatile uint32_t *)0xE000E010UL)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014UL)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018UL)
static uint32_t ticks(uint32_t from) { return (from - SYST_CVR) & 0xFFFFFFUL; }
static uint32_t start(void) { return SYST_CVR; }
static void calibrate(uint32_t n) {
    __asm volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n)::"cc");
}
#endif

static volatile casadi_real sink;

static void measurement(int k, casadi_real y[CABLEDAMP_CONTROLLER_NY]) {
    int i, phase = k % 40;
    casadi_real tri = (casadi_real)(phase < 20 ? phase - 10 : 30 - phase) / (casadi_real)10;
    for (i = 0; i < CABLEDAMP_CONTROLLER_NY; ++i) y[i] = cabledamp_controller_y_op[i];
    y[0] += tri * (casadi_real)1e-4;
    y[1] += tri * (casadi_real)2e-3;
    y[2] -= tri * (casadi_real)2e-3;
}

static void run(cabledamp_controller_t *c, int n, int step) {
    casadi_real y[CABLEDAMP_CONTROLLER_NY], u[CABLEDAMP_CONTROLLER_NU] = {0};
    int k;
    for (k = 0; k < n; ++k) {
        measurement(k, y);
        if (step) cabledamp_controller_update(c, y, u);
        sink = u[0] + y[0];
    }
}

int main(void) {
    cabledamp_controller_t c;
    cabledamp_controller_init(&c, 0);
#ifdef CABLEDAMP_BENCH_SYSTICK
    {
        uint32_t t, cal, empty, steps;
        SYST_RVR = 0xFFFFFFUL;
        SYST_CVR = 0;
        SYST_CSR = 5; /* enabled, processor clock, no interrupt */
        t = start();
        calibrate(N_CAL);
        cal = ticks(t);
        t = start();
        run(&c, N_STEPS, 0);
        empty = ticks(t);
        t = start();
        run(&c, N_STEPS, 1);
        steps = ticks(t);
        printf("cal %lu empty %lu steps %lu faults %ld\n", (unsigned long)cal, (unsigned long)empty,
               (unsigned long)steps, (long)c.fault_count);
    }
#else
    run(&c, N_STEPS, 1);
    printf("faults %ld\n", (long)c.fault_count);
#endif
    return 0;
}
"""


def sh(cmd: list[str], **kw) -> str:
    """Run a command; its stdout (raises with its output on failure)."""
    proc = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {proc.stdout[-2000:]}{proc.stderr[-2000:]}")
    return proc.stdout


def compile_objects(folder: Path, build: Path, cpu: str | None) -> dict[str, Path]:
    """controller.o, cabledamp_controller.o, cabledamp.o, plant.o at -O2 with stack usage files."""
    cc = "arm-none-eabi-gcc" if cpu else "cc"
    flags = [*(CPU[cpu] if cpu else []), "-std=c99", "-O2", "-ffunction-sections",
             "-fdata-sections", "-fstack-usage", "-Wno-unused-parameter"]  # fmt: skip
    build.mkdir(parents=True, exist_ok=True)
    out = {}
    for name in ("controller", "cabledamp_controller", "cabledamp", "plant"):
        out[name] = build / f"{name}.o"
        sh([cc, *flags, "-c", str(folder / f"{name}.c"), "-o", str(out[name])])
    return out


def text_size(objs: dict[str, Path], cpu: str | None) -> int:
    """.text of controller.o plus the controller functions of cabledamp_controller.o."""
    prefix = "arm-none-eabi-" if cpu else ""
    line = sh([f"{prefix}size", str(objs["controller"])]).splitlines()[1]
    text = int(line.split()[0])
    for row in sh([f"{prefix}nm", "-S", str(objs["cabledamp_controller"])]).splitlines():
        parts = row.split()
        if len(parts) == 4 and parts[3] in CONTROLLER_API and parts[2] in "tT":
            text += int(parts[1], 16)
    return text


def stack_of_step(build: Path) -> int:
    """Bytes of stack of the step's call chain (-fstack-usage)."""
    usage = {}
    for su in build.glob("*.su"):
        for row in su.read_text().splitlines():
            where, size, _ = row.split("\t")
            name = where.rsplit(":", 1)[-1].split(".")[0]  # f0.constprop.0: a clone of f0
            usage[name] = max(usage.get(name, 0), int(size))
    return sum(usage.get(name, 0) for name in STEP_CHAIN)


def instructions_qemu(folder: Path, build: Path, objs: dict[str, Path], cpu: str) -> float:
    """Instructions per step on QEMU (module docstring)."""
    (build / "bench.c").write_text(DRIVER)
    elf = build / "bench.elf"
    sh(["arm-none-eabi-gcc", *CPU[cpu], "-std=c99", "-O2", "-DCABLEDAMP_BENCH_SYSTICK",
        f"-DN_STEPS={N_STEPS}", f"-DN_CAL={N_CAL}", f"-I{folder}", str(build / "bench.c"),
        *(str(objs[n]) for n in ("controller", "cabledamp_controller", "cabledamp", "plant")),
        str(folder / "target_startup.c"), "-T", str(folder / "target_mps2.ld"),
        "--specs=rdimon.specs", "-Wl,--gc-sections", "-lm", "-lrdimon",
        "-o", str(elf)])  # fmt: skip
    out = sh(["qemu-system-arm", "-M", MACHINE[cpu], "-nographic", "-monitor", "none",
              "-serial", "none", "-icount", "shift=0", "-semihosting", "-kernel", str(elf)],
             timeout=600)  # fmt: skip
    m = re.search(r"cal (\d+) empty (\d+) steps (\d+) faults (-?\d+)", out)
    if not m or int(m.group(4)) != 0:
        raise RuntimeError(f"unexpected benchmark output: {out!r}")
    cal, empty, steps = (int(m.group(i)) for i in (1, 2, 3))
    return (steps - empty) / cal * (2 * N_CAL) / N_STEPS


def instructions_host(folder: Path, build: Path, objs: dict[str, Path]) -> float:
    """Instructions per step on x86-64 under callgrind."""
    (build / "bench.c").write_text(DRIVER)
    exe = build / "bench"
    sh(["cc", "-std=c99", "-O2", f"-DN_STEPS={N_STEPS}", f"-I{folder}", str(build / "bench.c"),
        *(str(objs[n]) for n in ("controller", "cabledamp_controller", "cabledamp", "plant")),
        "-lm", "-o", str(exe)])  # fmt: skip
    out_file = build / "callgrind.out"
    sh(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out_file}",
        "--toggle-collect=cabledamp_controller_update", str(exe)])  # fmt: skip
    m = re.search(r"^totals:\s+(\d+)", out_file.read_text(), re.M)
    if not m:
        raise RuntimeError("callgrind wrote no totals")
    return int(m.group(1)) / N_STEPS


def measure(root: Path) -> list[tuple[str, int, int, float]]:
    """(target, .text, stack, instructions per step) of every target."""
    folders = {}
    for precision in ("double", "single"):
        folders[precision] = root / precision
        generate(load_params(), folders[precision], Options(precision=precision))
    rows = []
    for label, cpu, precision in TARGETS:
        build = root / f"build-{cpu or 'host'}-{precision}"
        objs = compile_objects(folders[precision], build, cpu)
        if cpu:
            n = instructions_qemu(folders[precision], build, objs, cpu)
        else:
            n = instructions_host(folders[precision], build, objs)
        rows.append((label, text_size(objs, cpu), stack_of_step(build), n))
        print(f"{label}: .text {rows[-1][1]} B, stack {rows[-1][2]} B, {n:.0f} instructions")
    return rows


def main() -> int:
    missing = [t for t in ("arm-none-eabi-gcc", "qemu-system-arm", "valgrind", "cc")
               if shutil.which(t) is None]  # fmt: skip
    if missing:
        print(f"bench_targets: missing {', '.join(missing)}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="cabledamp-targets-") as tmp:
        rows = measure(Path(tmp))
    body = [
        "| target, controller precision | .text of the controller [B] | stack of the step [B] "
        "| instructions per step |",
        "| --- | ---: | ---: | ---: |",
        *(f"| {label} | {text:,} | {stack:,} | {n:,.0f} |" for label, text, stack, n in rows),
        "",
        f"-O2, arm-none-eabi-gcc {sh(['arm-none-eabi-gcc', '-dumpversion']).strip()}, "
        f"{sh(['qemu-system-arm', '--version']).splitlines()[0]}. .text: controller.o and the "
        "controller functions of cabledamp_controller.o; stack: -fstack-usage of the step's "
        "call chain; "
        f"instructions: {N_STEPS} steps on QEMU with -icount shift=0 against a calibration loop "
        "of known length (the ARM targets), callgrind (x86-64); see the script's docstring.",
    ]
    path = results_file.write("targets", "The controller on its targets", body)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
