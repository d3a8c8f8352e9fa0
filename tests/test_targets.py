"""The generated C on the targets it runs on: the single-precision folder (float throughout,
its error against the double controller), and the C tests cross-built for Cortex-M4F / M7 and
run on QEMU when the tools are installed."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cabledamp.codegen.generate import generate
from cabledamp.codegen.manifest import check_folder, folder_precision
from cabledamp.codegen.precision import SINGLE_CURRENT_BOUND, SINGLE_GAIN_BOUND_DB
from cabledamp.codegen.single import float_constants, float_libm, float_literal
from cabledamp.codegen.sources import Options
from cabledamp.derivation.parameters import load_params

ROOT = Path(__file__).resolve().parents[1]
CC = os.environ.get("CC", "cc")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror"]
FLOAT_STRICT = [*STRICT, "-Wdouble-promotion", "-Wfloat-conversion"]
M4F = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
ARM_TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-nm", "qemu-system-arm", "cmake")


@pytest.fixture(scope="module")
def folders(tmp_path_factory) -> dict[str, Path]:
    """A double and a single folder of the bundled defaults, generated with these sources."""
    root = tmp_path_factory.mktemp("precision")
    out = {}
    for precision in ("double", "single"):
        out[precision] = root / precision
        generate(load_params(), out[precision], Options(precision=precision))
    return out


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, check=False, **kw)


# --- the float rewrite ---------------------------------------------------------------------
def test_float_literals_are_the_nearest_float_in_shortest_form():
    assert float_literal("2.9999999999999999e-01") == "0.3f"
    assert float_literal("1.") == "1.0f"
    assert float_literal("9.9999999999999998e-13") == "1e-12f"
    assert np.float32(float_literal("0.1234567891234")[:-1]) == np.float32(0.1234567891234)
    with pytest.raises(ValueError):
        float_literal("1e-60")  # underflows to zero in single precision
    with pytest.raises(ValueError):
        float_literal("1e60")


def test_the_rewrite_leaves_integers_comments_strings_and_suffixed_constants():
    src = '/* 1.5 fabs(x) */ a=1.5; i=arg[1][21]; s="2.5"; c=0x1.8p3; f=2.5f; l=10L; h=fmax (a, b);'
    out = float_libm(float_constants(src))
    assert out == (
        '/* 1.5 fabs(x) */ a=1.5f; i=arg[1][21]; s="2.5"; c=0x1.8p3; f=2.5f; l=10L; h=fmaxf (a, b);'
    )
    assert (
        float_libm("casadi_fabs(x); CASADI_PREFIX(fabs)") == "casadi_fabs(x); CASADI_PREFIX(fabs)"
    )


# --- the single folder ---------------------------------------------------------------------
def test_single_folder_states_its_precision_and_checks(folders):
    single = folders["single"]
    assert folder_precision(single) == "single"
    assert "Precision: single" in (single / "README.md").read_text()
    assert not check_folder(single, Options(precision="single")).differing
    # the precision is part of the input hash: the folder is not a double folder
    assert check_folder(single, Options()).inputs_differ
    names = sorted(p.name for p in single.iterdir())
    assert names == sorted(p.name for p in folders["double"].iterdir())


def test_single_folder_bytes_are_deterministic(folders, tmp_path):
    again = tmp_path / "again"
    generate(load_params(), again, Options(precision="single"), force=True)
    for path in folders["single"].iterdir():
        assert (again / path.name).read_bytes() == path.read_bytes(), path.name


def test_single_controller_has_no_double_constant_or_call(folders):
    text = (folders["single"] / "controller.c").read_text()
    assert "#define casadi_real float" in text
    body = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    doubles = [
        t
        for t in re.findall(r"(?<![\w.])\.?\d[\w.]*(?:[eE][+-]\d+)?f?", body)
        if re.fullmatch(r"\d*\.\d*(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+", t)
    ]
    assert doubles == []
    assert not re.search(r"\b(fabs|fmax|fmin|sqrt|tanh)\s*\(", body)


@pytest.mark.skipif(shutil.which(CC) is None, reason=f"no C compiler ({CC})")
def test_single_folder_is_float_clean_and_passes_its_tests_under_sanitizers(folders, tmp_path):
    src = folders["single"]
    for name in ("controller.c", "cabledamp_controller.c", "cabledamp.c", "plant.c"):
        extra = ["-Wno-unused-parameter"] if name in ("controller.c", "plant.c") else []
        proc = _run([CC, *FLOAT_STRICT, *extra, "-O2", "-c", str(src / name), "-o", "/dev/null"])
        assert proc.returncode == 0, proc.stderr
    san = ["-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
    exe = tmp_path / "tests"
    sources = [
        str(src / n)
        for n in (
            "test_cabledamp.c",
            "plant.c",
            "controller.c",
            "cabledamp_controller.c",
            "cabledamp.c",
        )
    ]
    proc = _run([CC, *STRICT, "-Wno-unused-parameter", *san, *sources, "-lm", "-o", str(exe)])
    assert proc.returncode == 0, proc.stderr
    proc = _run([str(exe)], timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert re.search(r"^\d+ passed, 0 failed$", proc.stdout, re.M)


def _harness(folder: Path, build: Path) -> Path:
    build.mkdir(parents=True, exist_ok=True)
    exe = build / "harness"
    names = ("harness.c", "plant.c", "controller.c", "cabledamp_controller.c", "cabledamp.c")
    proc = _run([CC, *STRICT, "-Wno-unused-parameter", "-O2", *(str(folder / n) for n in names),
                 "-lm", "-o", str(exe)])  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return exe


def _sine_gain(t: np.ndarray, v: np.ndarray, f: float) -> float:
    """Amplitude of v at f (least squares on sin, cos and a constant)."""
    A = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t), np.ones_like(t)])
    c = np.linalg.lstsq(A, v, rcond=None)[0]
    return float(np.hypot(c[0], c[1]))


@pytest.mark.skipif(shutil.which(CC) is None, reason=f"no C compiler ({CC})")
def test_single_against_double_closed_loop_on_the_nonlinear_model(folders, tmp_path):
    """Tip-force sines around the beam's mode, then 20 s at rest: currents within 1e-3 A of
    the double controller's, |x_n/w| within 0.2 dB at every frequency."""
    p = load_params()
    f0 = float(np.sqrt(p["k"] / p["m"]) / (2 * np.pi))
    Ts, seg, amp = 1e-3, 3000, 2.0
    freqs = [f0 * r for r in (0.5, 0.8, 0.95, 1.0, 1.05, 1.25, 2.0)]
    w = np.concatenate([amp * np.sin(2 * np.pi * f * Ts * np.arange(seg)) for f in freqs])
    w = np.concatenate([w, np.zeros(20000)])
    t = Ts * np.arange(len(w))
    force = tmp_path / "force.csv"
    np.savetxt(
        force, np.column_stack([t, w]), delimiter=",", header="t,w", comments="", fmt="%.17g"
    )
    runs = {}
    for precision, folder in folders.items():
        out = tmp_path / f"{precision}.csv"
        proc = _run([str(_harness(folder, tmp_path / precision)), str(force), str(out)])
        assert proc.returncode == 0, proc.stderr
        runs[precision] = np.genfromtxt(out, delimiter=",", names=True)
    d, s = runs["double"], runs["single"]
    di = max(np.max(np.abs(d[c] - s[c])) for c in ("i1", "i2"))
    assert di <= SINGLE_CURRENT_BOUND, di
    for k, f in enumerate(freqs):
        sl = slice(k * seg + seg // 2, (k + 1) * seg)  # the second half: settled
        g = [_sine_gain(t[sl], r["x_n"][sl], f) / amp for r in (d, s)]
        assert abs(20 * np.log10(g[1] / g[0])) <= SINGLE_GAIN_BOUND_DB, (f, g)
    rest = slice(len(freqs) * seg + 10000, None)  # the last 10 s at rest: no drift
    assert np.max(np.abs(s["i1"][rest] - d["i1"][rest])) <= SINGLE_CURRENT_BOUND


# --- cross-built, on QEMU --------------------------------------------------------------------
def _missing_tools() -> list[str]:
    return [t for t in ARM_TOOLS if shutil.which(t) is None]


needs_arm = pytest.mark.skipif(
    bool(_missing_tools()),
    reason="the cross toolchain and QEMU are not installed (missing: "
    + ", ".join(_missing_tools())
    + "; apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm cmake)",
)


@needs_arm
def test_single_controller_object_calls_no_soft_double_helper(folders, tmp_path):
    src = folders["single"]
    obj = tmp_path / "controller.o"
    proc = _run(["arm-none-eabi-gcc", *M4F, *FLOAT_STRICT, "-Wno-unused-parameter", "-O2",
                 "-c", str(src / "controller.c"), "-o", str(obj)])  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    undefined = _run(["arm-none-eabi-nm", "-u", str(obj)]).stdout.split()
    assert not [u for u in undefined if u.startswith("__aeabi_d")], undefined
    assert not {"fmax", "fmin", "fabs"} & set(undefined), undefined


@needs_arm
@pytest.mark.parametrize(
    "precision, cpu", [("single", "cortex-m4"), ("double", "cortex-m7")], ids=["m4f", "m7"]
)
def test_c_tests_and_harness_on_qemu(folders, tmp_path, precision, cpu):
    """The folder's CMake with its toolchain file: the C tests and the harness on QEMU, built
    in a folder deep enough that the harness's files named by absolute paths would exceed the
    255 characters newlib's semihosting start-up keeps of the command line."""
    src, build = folders[precision], tmp_path / ("deep-" + "x" * 120) / "build"
    for cmd in (
        ["cmake", "-S", str(src), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release",
         f"-DCMAKE_TOOLCHAIN_FILE={src / 'arm-none-eabi.cmake'}", f"-DCABLEDAMP_ARM_CPU={cpu}"],
        ["cmake", "--build", str(build), "-j", "2"],
        ["ctest", "--test-dir", str(build), "--output-on-failure", "--timeout", "600"],
    ):  # fmt: skip
        proc = _run(cmd, timeout=900)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "100% tests passed" in proc.stdout


def _doc_lines(page: Path) -> list[str]:
    """The shell lines of a page's first ```sh block that cross-builds, continuations joined."""
    block = next(
        b
        for b in re.findall(r"```sh\n(.*?)```", page.read_text(encoding="utf-8"), flags=re.S)
        if "arm-none-eabi.cmake" in b
    )
    return [ln for ln in block.replace("\\\n", " ").splitlines() if ln.strip()]


def test_the_documented_cross_build_names_absolute_toolchain_files():
    lines = _doc_lines(ROOT / "docs" / "embedded.md")
    files = [m for ln in lines for m in re.findall(r"-DCMAKE_TOOLCHAIN_FILE=(\S+)", ln)]
    assert len(files) == 2 and all(f.startswith("$PWD/") for f in files)
    # every configured build folder is also built and tested
    for folder in re.findall(r"cmake -S \S+ -B (\S+)", "\n".join(lines)):
        assert f"cmake --build {folder} && ctest --test-dir {folder}" in "\n".join(lines), folder


@needs_arm
@pytest.mark.slow
def test_the_documented_cross_build_runs_as_printed(tmp_path):
    """docs/embedded.md's lines run literally (but apt-get) beside a copy of generated/: the
    single folder on the M4F and the double one on the M7, their tests on QEMU."""
    shutil.copytree(ROOT / "generated", tmp_path / "generated")
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    ran = []
    for line in _doc_lines(ROOT / "docs" / "embedded.md"):
        if line.startswith("apt-get"):
            continue
        proc = _run(["bash", "-ec", line], cwd=tmp_path, env=env, timeout=1800)
        assert proc.returncode == 0, line + "\n" + proc.stdout[-3000:] + proc.stderr[-3000:]
        ran.append(proc.stdout)
    assert sum("100% tests passed" in out for out in ran) == 2
    assert (tmp_path / "build-m7" / "cabledamp_tests").is_file()
