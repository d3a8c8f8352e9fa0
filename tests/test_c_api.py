"""The integrator's C API of a generated folder: a prefix per design, a header that stands on
its own, the precision checked at link time, the design hash; two designs in one program."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from fixtures import other_stand

from cabledamp.cli import main
from cabledamp.codegen.generate import generate
from cabledamp.codegen.manifest import folder_prefix, read_manifest
from cabledamp.codegen.sources import Options
from cabledamp.core.toolchain import find_compiler
from cabledamp.derivation.parameters import load_params

ROOT = Path(__file__).resolve().parents[1]
CC = find_compiler()
STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror"]
LIB = ("controller.c", "cabledamp_controller.c")

pytestmark = pytest.mark.skipif(
    CC is None or shutil.which("nm") is None, reason="needs a C compiler and nm"
)

# one sample stream for every controller: rest, a sine on the tip, a dropout, a jump
DRIVER = r"""
static void drive(int k, const double y_op[4], double y[4]) {
    double t = 1e-3 * k;
    y[0] = y_op[0] + (k > 50 ? 2e-4 * sin(60.0 * t) : 0.0);
    y[1] = y_op[1] + (k > 50 ? 3e-3 * sin(60.0 * t + 0.3) : 0.0);
    y[2] = y_op[2] - (k > 50 ? 3e-3 * sin(60.0 * t + 0.2) : 0.0);
    y[3] = 0.0;
    if (k >= 300 && k < 320) y[0] = NAN;
    if (k >= 500 && k < 503) y[0] += 0.01;
}
"""

RUN = r"""
static int run_{p}(void) {{
    static {p}_controller_t c;
    {p}_real_t y[4], u[2];
    double yd[4], op[4];
    int k, i;
    if ({p}_controller_init(&c, 0) != {P}_OK) return 1;
    for (i = 0; i < 4; ++i) op[i] = (double){p}_controller_y_op[i];
    for (k = 0; k < 800; ++k) {{
        drive(k, op, yd);
        for (i = 0; i < 4; ++i) y[i] = ({p}_real_t)yd[i];
        if ({p}_controller_update(&c, y, u) != {P}_OK) return 1;
        printf("{p} %d %a %a %d %d\n", k, (double)u[{P}_U_I1], (double)u[{P}_U_I2],
               (int){p}_controller_fault_flag(&c), (int){p}_controller_fault_count(&c));
    }}
    printf("{p} hash %s\n", {p}_controller_design_hash());
    return 0;
}}
"""


@pytest.fixture(scope="module")
def folders(tmp_path_factory) -> dict[str, Path]:
    """Two designs: the bundled one in double (default prefix) and another stand in single
    (prefix axis_y); and the bundled one in single under the default prefix."""
    root = tmp_path_factory.mktemp("axes")
    out = {"cabledamp": root / "axis_x", "axis_y": root / "axis_y", "single": root / "single"}
    generate(load_params(), out["cabledamp"], Options())
    generate(other_stand(), out["axis_y"], Options(precision="single", prefix="axis_y"))
    generate(load_params(), out["single"], Options(precision="single"))
    return out


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=600, **kw)


def _objects(folder: Path, build: Path) -> list[Path]:
    """The controller library of a folder, compiled strictly."""
    build.mkdir(parents=True, exist_ok=True)
    objs = []
    for name in LIB:
        extra = ["-Wno-unused-parameter"] if name == "controller.c" else []
        obj = build / f"{folder.name}_{name[:-2]}.o"
        proc = _run([CC, *STRICT, *extra, "-O2", "-c", str(folder / name), "-o", str(obj)])
        assert proc.returncode == 0, proc.stderr
        objs.append(obj)
    return objs


def _program(tmp: Path, name: str, includes: list[str], prefixes: list[str], objs: list[Path]):
    """A program that runs the named controllers on the same samples; its link result."""
    runs = "".join(RUN.format(p=p, P=p.upper()) for p in prefixes)
    calls = " || ".join(f"run_{p}()" for p in prefixes)
    text = "#include <math.h>\n#include <stdio.h>\n"
    text += "".join(f'#include "{inc}"\n' for inc in includes)
    text += DRIVER + runs + f"int main(void) {{ return ({calls}) ? 1 : 0; }}\n"
    src = tmp / f"{name}.c"
    src.write_text(text)
    exe = tmp / name
    proc = _run([CC, *STRICT, "-O2", f"-I{tmp.parent}", str(src), *map(str, objs), "-lm",
                 "-o", str(exe)])  # fmt: skip
    return exe, proc


def _lines(exe: Path, prefix: str) -> list[str]:
    proc = _run([str(exe)])
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr
    out = [ln for ln in proc.stdout.splitlines() if ln.startswith(prefix + " ")]
    assert len(out) == 801
    return out


def test_every_external_symbol_carries_the_prefix(folders, tmp_path):
    for prefix in ("cabledamp", "axis_y"):
        folder = folders[prefix]
        proc = _run(["make", "-s", "-C", str(folder), f"O={tmp_path / prefix}"])
        assert proc.returncode == 0, proc.stderr
        objs = sorted((tmp_path / prefix).glob("*.o"))
        assert len(objs) == 4
        nm = _run(["nm", "-g", "--defined-only", *map(str, objs)]).stdout
        names = [ln.split()[-1] for ln in nm.splitlines() if len(ln.split()) == 3]
        assert len(names) > 50
        assert [n for n in names if not n.startswith(prefix + "_")] == []
        assert f"{prefix}_controller_real_{'double' if prefix == 'cabledamp' else 'float'}" in names
    text = (folders["axis_y"] / "cabledamp_controller.h").read_text()
    assert "AXIS_Y_CONTROLLER_API_H" in text and "typedef float axis_y_real_t;" in text
    assert not re.search(
        r"\bcabledamp_\w+|\bCABLEDAMP_\w+", text.replace("cabledamp_controller.", "")
    )
    cmake = (folders["axis_y"] / "CMakeLists.txt").read_text()
    assert "add_library(axis_y_controller STATIC" in cmake and "AXIS_Y_BUILD_TESTS" in cmake
    assert folder_prefix(folders["axis_y"]) == "axis_y"


def test_a_prefixed_folder_passes_its_c_tests_and_its_check(folders, tmp_path, capsys):
    """The C tests and the harness of the axis_y folder, built with ASan and UBSan."""
    folder = folders["axis_y"]
    san = "-O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all"
    proc = _run(
        ["make", "-s", "-C", str(folder), f"O={tmp_path}", f"CFLAGS={san}", "check"],
        env={**os.environ, "ASAN_OPTIONS": "detect_leaks=1"},
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert re.search(r"^\d+ passed, 0 failed$", proc.stdout, re.M)
    assert (tmp_path / "axis_y_tests").is_file() and (tmp_path / "libaxis_y.a").is_file()
    assert main(["generate", "--check", "--out", str(folder)]) == 0  # the prefix from MANIFEST
    assert "up to date" in capsys.readouterr().out
    # another prefix is another input
    assert main(["generate", "--check", "--prefix", "axis_z", "--out", str(folder)]) == 1


def test_two_designs_link_into_one_program_bit_for_bit(folders, tmp_path):
    """Axis x (double) and axis y (single, another stand) in one program, each header after
    the other folder's controller.h (casadi_real float, then double): each axis's currents,
    flags and counts are bit for bit those of the axis alone."""
    root = tmp_path / "fw"
    for prefix in ("cabledamp", "axis_y"):
        shutil.copytree(folders[prefix], root / prefix)
    build = root / "build"
    objs = {p: _objects(root / p, build) for p in ("cabledamp", "axis_y")}
    both, proc = _program(
        build,
        "both",
        ["axis_y/controller.h", "cabledamp/cabledamp_controller.h",
         "cabledamp/controller.h", "axis_y/cabledamp_controller.h"],
        ["cabledamp", "axis_y"],
        objs["cabledamp"] + objs["axis_y"],
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    for p in ("cabledamp", "axis_y"):
        alone, proc = _program(build, f"alone_{p}", [f"{p}/cabledamp_controller.h"], [p], objs[p])
        assert proc.returncode == 0, proc.stderr
        together = _lines(both, p)
        assert together == _lines(alone, p)
        assert together[-1] == f"{p} hash {read_manifest(folders[p]).content_hash}"
        flags = {int(ln.split()[4]) for ln in together[:-1]}
        assert flags >= {0, 1, 2}  # valid samples, the dropout, the jump
    x, y = _lines(both, "cabledamp"), _lines(both, "axis_y")
    assert x[0].split()[2] != y[0].split()[2]  # two designs: other preload currents


def test_header_and_library_of_other_precisions_do_not_link(folders, tmp_path):
    double, single = folders["cabledamp"], folders["single"]
    objs = _objects(single, tmp_path / "lib")
    (tmp_path / "dbl").mkdir()
    shutil.copy(double / "cabledamp_controller.h", tmp_path / "dbl" / "cabledamp_controller.h")
    _, proc = _program(tmp_path / "dbl", "mixed", ["cabledamp_controller.h"], ["cabledamp"], objs)
    assert proc.returncode != 0
    assert "cabledamp_controller_real_double" in proc.stderr
    _, proc = _program(tmp_path, "same", [f"{single}/cabledamp_controller.h"], ["cabledamp"], objs)
    assert proc.returncode == 0, proc.stderr


def test_the_library_refuses_a_header_of_another_folder(folders, tmp_path):
    """cabledamp_controller.c beside the other precision's controller.h does not compile."""
    mixed = tmp_path / "mixed"
    shutil.copytree(folders["cabledamp"], mixed)
    shutil.copy(folders["single"] / "controller.h", mixed / "controller.h")
    proc = _run([CC, *STRICT, "-c", str(mixed / "cabledamp_controller.c"), "-o", "/dev/null"])
    assert proc.returncode != 0


def test_the_design_hash_is_the_manifests_content_hash(folders):
    for prefix in ("cabledamp", "axis_y"):
        header = (folders[prefix] / "cabledamp_controller.h").read_text()
        m = re.search(rf'#define {prefix.upper()}_DESIGN_HASH "([0-9a-f]{{64}})"', header)
        assert m and m.group(1) == read_manifest(folders[prefix]).content_hash
    assert (
        read_manifest(folders["cabledamp"]).content_hash
        != read_manifest(folders["axis_y"]).content_hash
    )


def test_counts_are_integer_macros_and_no_raw_offsets_in_templates(folders):
    header = (folders["cabledamp"] / "cabledamp_controller.h").read_text()
    for name in ("FAULT_OUTAGE_FULL", "FAULT_REACQUIRE", "FAULT_DWELL_X_N", "RECOVERY_DROP"):
        assert re.search(rf"#define CABLEDAMP_{name} \d+ ", header), name
    assert "#define CABLEDAMP_FAULT_OUTAGE_FULL 10 " in header
    for path in (ROOT / "templates").glob("*.j2"):
        assert not re.search(r"\bs\[\d+\]|\bs\[\{\{ (?!PREFIX )", path.read_text()), path.name


@pytest.mark.parametrize("bad", ["9axis", "axis-y", "axis_", "a__b", "int", ""])
def test_a_bad_prefix_exits_2_with_one_line_and_writes_nothing(bad, tmp_path, capsys):
    out = tmp_path / "gen"
    assert main(["generate", "--prefix", bad, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "prefix" in err[0]
    assert not out.exists()


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("cmake") is None, reason="needs cmake")
def test_the_two_axes_example_builds_as_printed(tmp_path, monkeypatch):
    """docs/generated-c.md, "Two axes in one firmware": its commands, CMakeLists.txt and
    main.c as printed."""
    page = (ROOT / "docs" / "generated-c.md").read_text(encoding="utf-8")
    section = page.split("## Two axes in one firmware", 1)[1].split("\n## ", 1)[0]
    sh = re.findall(r"```sh\n(.*?)```", section, flags=re.S)
    (tmp_path / "CMakeLists.txt").write_text(re.search(r"```cmake\n(.*?)```", section, re.S)[1])
    (tmp_path / "main.c").write_text(re.search(r"```c\n(.*?)```", section, re.S)[1])
    monkeypatch.chdir(tmp_path)
    for line in sh[0].splitlines():
        argv = line.split()
        assert argv[0] == "cabledamp"
        assert main(argv[1:]) == 0
    for line in sh[1].splitlines():
        proc = _run(["bash", "-ec", line], cwd=tmp_path)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("axis_")]
    for axis, line in zip(("axis_x", "axis_y"), lines, strict=True):
        assert line.split()[:2] == [axis, read_manifest(tmp_path / axis).content_hash]


ARM_TOOLS = ("arm-none-eabi-gcc", "qemu-system-arm", "cmake")


@pytest.mark.slow
@pytest.mark.skipif(
    any(shutil.which(t) is None for t in ARM_TOOLS),
    reason="the cross toolchain and QEMU are not installed",
)
def test_a_prefixed_single_folder_on_the_m4f_under_qemu(folders, tmp_path):
    """axis_y's CMake with its toolchain file (options prefixed): its C tests and harness on
    QEMU's mps2-an386."""
    src, build = folders["axis_y"], tmp_path / "build-m4"
    for cmd in (
        ["cmake", "-S", str(src), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release",
         f"-DCMAKE_TOOLCHAIN_FILE={src / 'arm-none-eabi.cmake'}", "-DAXIS_Y_ARM_CPU=cortex-m4"],
        ["cmake", "--build", str(build), "-j", "2"],
        ["ctest", "--test-dir", str(build), "--output-on-failure", "--timeout", "600"],
    ):  # fmt: skip
        proc = _run(cmd)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "100% tests passed" in proc.stdout and "axis_y_unit_tests" in proc.stdout
