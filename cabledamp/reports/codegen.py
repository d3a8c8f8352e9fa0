"""The "Generated C" section of the ``cabledamp run`` report.

Generates the folder for the parameter set into ``outdir/generated``, compiles it with the strict
flags the generated code promises (``-std=c99 -Wall -Wextra -pedantic -Werror``; CasADi's files may
add ``-Wno-unused-parameter``), runs the C unit tests and the closed-loop harness against the Python
reference, checks the objects with ``nm`` (no heap, no writable globals, every exported symbol
prefixed ``cabledamp_``), and plots the harness's closed loop. No network.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cabledamp.core.params import Params
from cabledamp.core.toolchain import find_compiler, no_compiler_message

STRICT = ("-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror")
CASADI_FILES = ("plant.c", "controller.c")
LIB_SOURCES = ("plant.c", "controller.c", "cabledamp_controller.c", "cabledamp.c")
PROGRAMS = (("cabledamp_harness", "harness.c"), ("cabledamp_tests", "test_cabledamp.c"))


@dataclass
class BuildReport:
    """What compiling and running the generated folder gave."""

    compiler: str | None
    ok: bool = False
    log: list[str] = field(default_factory=list)
    tests_line: str = ""
    harness_lines: list[str] = field(default_factory=list)
    heap_symbols: list[str] = field(default_factory=list)
    writable: list[str] = field(default_factory=list)
    unprefixed: list[str] = field(default_factory=list)


def _run(cmd: list[str], cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=300)


def build_and_test(folder: Path, build: Path) -> BuildReport:
    """Compile ``folder`` strictly into ``build``, run the C tests and the harness, inspect nm."""
    cc = find_compiler()
    rep = BuildReport(cc)
    if cc is None:
        rep.log.append(f"{no_compiler_message()}; the C was generated but not compiled")
        return rep
    build.mkdir(parents=True, exist_ok=True)
    objs: dict[str, Path] = {}
    for name in (*LIB_SOURCES, "harness.c", "test_cabledamp.c"):
        flags = [*STRICT, "-O2"] + (["-Wno-unused-parameter"] if name in CASADI_FILES else [])
        obj = build / f"{name[:-2]}.o"
        proc = _run([cc, *flags, "-c", str(folder / name), "-o", str(obj)])
        if proc.returncode != 0:
            rep.log.append(f"{name}: compile failed: {proc.stderr.strip().splitlines()[:3]}")
            return rep
        objs[name] = obj
    lib = [str(objs[n]) for n in LIB_SOURCES]
    for exe, src in PROGRAMS:
        proc = _run([cc, str(objs[src]), *lib, "-lm", "-o", str(build / exe)])
        if proc.returncode != 0:
            rep.log.append(f"{exe}: link failed: {proc.stderr.strip()[:300]}")
            return rep
    if shutil.which("nm"):
        for name, obj in objs.items():
            for line in _run(["nm", str(obj)]).stdout.splitlines():
                parts = line.split()
                if parts[-2:-1] == ["U"] and parts[-1] in ("malloc", "calloc", "realloc", "free"):
                    rep.heap_symbols.append(f"{name}: {parts[-1]}")
                if len(parts) == 3 and parts[1] in "dDbBCGgSsV":
                    rep.writable.append(f"{name}: {parts[2]}")
                if (
                    name in LIB_SOURCES
                    and len(parts) == 3
                    and parts[1].isupper()
                    and not parts[2].startswith("cabledamp_")
                ):
                    rep.unprefixed.append(f"{name}: {parts[2]}")
    tests = _run([str(build / "cabledamp_tests")])
    m = re.search(r"^\d+ passed, \d+ failed$", tests.stdout, re.M)
    rep.tests_line = m.group(0) if m else tests.stdout.strip()[-200:]
    harness = _run(
        [
            str(build / "cabledamp_harness"),
            str(folder / "tip_force.csv"),
            str(build / "closed_loop.csv"),
            str(folder / "closed_loop_reference.csv"),
        ]
    )
    rep.harness_lines = harness.stdout.strip().splitlines()
    rep.ok = (
        tests.returncode == 0
        and harness.returncode == 0
        and not rep.heap_symbols
        and not rep.writable
        and not rep.unprefixed
    )
    if tests.returncode != 0:
        rep.log.append(f"C unit tests failed (exit {tests.returncode})")
    if harness.returncode != 0:
        rep.log.append(f"harness failed (exit {harness.returncode}): {harness.stderr.strip()}")
    return rep


def _plot(build: Path, folder: Path, png: Path) -> bool:
    path = build / "closed_loop.csv"
    if not path.is_file():
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = np.loadtxt(path, delimiter=",", skiprows=1)
    py = np.loadtxt(folder / "closed_loop_reference.csv", delimiter=",", skiprows=1)
    w = np.loadtxt(folder / "tip_force.csv", delimiter=",", skiprows=1)[:, 1]
    t = c[:, 0]
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.0), sharex=True)
    axes[0].plot(t, w, color="0.4")
    axes[0].set_ylabel("tip force w [N]")
    axes[1].plot(t, 1e6 * c[:, 1], label="C harness")
    axes[1].plot(t, 1e6 * py[:, 1], "--", label="Python (CasADi)")
    axes[1].set_ylabel("x_n [µm]")
    axes[1].legend(loc="upper right")
    axes[2].plot(t, c[:, 4], label="i1 (C)")
    axes[2].plot(t, c[:, 5], label="i2 (C)")
    axes[2].set_ylabel("current [A]")
    axes[2].set_xlabel("t [s]")
    axes[2].legend(loc="right")
    dev = np.abs(c[:, 1:] - py[:, 1:]).max()
    fig.suptitle(f"Generated C in closed loop vs Python: max |C - Python| = {dev:.2g}")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return True


def codegen_section(params: Params, outdir: Path) -> str:
    """Markdown: generate into outdir/generated, compile strictly, run the C tests, summarize."""
    from cabledamp.codegen.generate import generate

    outdir = Path(outdir)
    folder = outdir / "generated"
    result = generate(params, folder)
    build = outdir / "generated-build"
    rep = build_and_test(folder, build)
    lines = [
        f"`cabledamp generate` wrote {len(result.files)} files into `{folder.name}/` "
        f"(content hash `{result.content_hash[:16]}…`; "
        f"{'regenerated' if result.written else 'already up to date'}).",
        "",
    ]
    header = (folder / "plant.h").read_text(encoding="utf-8")
    ctrl_h = (folder / "controller.h").read_text(encoding="utf-8")
    sizes = {
        m.group(1): m.group(2)
        for m in re.finditer(r"#define (\w+_SZ_W|CABLEDAMP_\w+) (\S+)", header + ctrl_h)
    }
    lines += [
        "| item | value |",
        "| --- | --- |",
        f"| states NX, parameters NP | {sizes.get('CABLEDAMP_PLANT_NX')}, "
        f"{sizes.get('CABLEDAMP_PLANT_NP')} |",
        f"| sample time CABLEDAMP_TS | {sizes.get('CABLEDAMP_TS')} s |",
        f"| controller states NS | {sizes.get('CABLEDAMP_CONTROLLER_NS')} |",
        f"| work doubles (ode, step, linearization, controller) | "
        f"{sizes.get('cabledamp_plant_ode_SZ_W')}, {sizes.get('cabledamp_plant_step_SZ_W')}, "
        f"{sizes.get('cabledamp_plant_linearization_SZ_W')}, "
        f"{sizes.get('cabledamp_controller_step_SZ_W')} |",
        f"| compiler | `{rep.compiler or 'none'}` with `{' '.join(STRICT)}` |",
        f"| C unit tests | {rep.tests_line or 'not run'} |",
        f"| heap symbols (malloc/calloc/realloc/free) | {', '.join(rep.heap_symbols) or 'none'} |",
        f"| writable globals (.data/.bss) | {', '.join(rep.writable) or 'none'} |",
        f"| exported symbols without `cabledamp_` | {', '.join(rep.unprefixed) or 'none'} |",
        f"| overall | {'pass' if rep.ok else 'FAIL'} |",
        "",
    ]
    if rep.harness_lines:
        lines += ["Closed-loop harness against the Python closed loop:", "", "```"]
        lines += rep.harness_lines
        lines += ["```", ""]
    if rep.log:
        lines += ["Problems:", ""] + [f"- {entry}" for entry in rep.log] + [""]
    png = outdir / "codegen_closed_loop.png"
    if _plot(build, folder, png):
        lines += [f"![closed loop of the generated C]({png.name})", ""]
    return "\n".join(lines)
