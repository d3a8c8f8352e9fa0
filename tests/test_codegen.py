"""Generated C: strict-clean, allocation-free, sanitizer-clean, equal to Python; the pieces
(emission, rendering, the plant step); regeneration after a model change."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import jinja2
import numpy as np
import pytest
from fixtures import other_stand

from cabledamp.cli import main
from cabledamp.codegen import emit, render
from cabledamp.codegen.sources import Options, build_sources
from cabledamp.derivation.effects import build_model, param_values
from cabledamp.derivation.parameters import load_params, to_toml
from cabledamp.numerics.casadi_functions import plant_ode, rk4_step

ROOT = Path(__file__).resolve().parents[1]
CHECKED_IN = ROOT / "generated"
CC = os.environ.get("CC", "cc")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror"]
CASADI_FILES = {"plant.c", "controller.c"}
LIB_SOURCES = ["plant.c", "controller.c", "cabledamp_controller.c", "cabledamp.c"]


def compile_folder(src: Path, build: Path, extra: list[str]) -> dict[str, Path]:
    """Compile every C file with the strict flags (CasADi's files may add -Wno-unused-parameter)."""
    build.mkdir(parents=True, exist_ok=True)
    objs = {}
    for name in [*LIB_SOURCES, "harness.c", "test_cabledamp.c"]:
        flags = STRICT + (["-Wno-unused-parameter"] if name in CASADI_FILES else []) + extra
        obj = build / (name[:-2] + ".o")
        subprocess.run(
            [CC, *flags, "-c", str(src / name), "-o", str(obj)],
            check=True,
            capture_output=True,
            text=True,
        )
        objs[name] = obj
    lib = [str(objs[n]) for n in LIB_SOURCES]
    for exe, main_obj in (("harness", "harness.c"), ("tests", "test_cabledamp.c")):
        subprocess.run(
            [CC, *extra, str(objs[main_obj]), *lib, "-lm", "-o", str(build / exe)],
            check=True,
            capture_output=True,
            text=True,
        )
    return objs


def run_c_tests(build: Path, env: dict[str, str] | None = None) -> str:
    proc = subprocess.run(
        [str(build / "tests")], capture_output=True, text=True, env=env, timeout=60
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    m = re.search(r"^(\d+) passed, (\d+) failed$", proc.stdout, re.M)
    assert m, proc.stdout
    assert int(m.group(1)) > 100 and int(m.group(2)) == 0
    return proc.stdout + proc.stderr


def run_harness(build: Path, folder: Path, out: Path, prefix: list[str] | None = None):
    return subprocess.run(
        [
            *(prefix or []),
            str(build / "harness"),
            str(folder / "tip_force.csv"),
            str(out),
            str(folder / "closed_loop_reference.csv"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.fixture(scope="module")
def built(fresh, tmp_path_factory) -> tuple[Path, dict[str, Path]]:
    build = tmp_path_factory.mktemp("build")
    return build, compile_folder(fresh, build, ["-O2"])


# --- build checks ----------------------------------------------------------------------------
def test_strict_flags_and_c_unit_tests(built):
    build, _ = built
    out = run_c_tests(build)
    assert "FAIL" not in out


def test_harness_equals_the_python_closed_loop(fresh, built, tmp_path):
    build, _ = built
    proc = run_harness(build, fresh, tmp_path / "cl.csv")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "closed loop matches the reference" in proc.stdout
    c_rows = np.loadtxt(tmp_path / "cl.csv", delimiter=",", skiprows=1)
    # the Python closed loop, recomputed here from the same CasADi functions
    params = load_params()
    src = build_sources(params)
    w = np.loadtxt(fresh / "tip_force.csv", delimiter=",", skiprows=1)[:, 1]
    x = np.array(c_rows[0, 1:4].tolist() + [0.0, 0.0, 0.0])
    start = np.loadtxt(fresh / "closed_loop_reference.csv", delimiter=",", skiprows=1)[0]
    assert np.allclose(x[:3], start[1:4], rtol=0, atol=0)
    pv = param_values(src.model, params)
    s = np.array(src.controller.s0)
    # the drives receive each command n_delay samples later (the preload before)
    way = [np.array(src.controller.info.u_pre)] * int(src.controller.info.n_delay)
    py = []
    for wk in w:
        u, s_next = src.controller.step([x[0], x[1], x[2], 0.0], s)
        u = np.array(u).ravel()
        if way:
            u, way = way[-1], [u, *way[:-1]]
        py.append([x[0], x[1], x[2], u[0], u[1]])
        x = np.array(src.plant.step(x, u, [0.0, 0.0, wk], pv)).ravel()
        s = np.array(s_next).ravel()
    py = np.array(py)
    assert c_rows.shape == (len(w), 6)
    scale = np.abs(py).max(axis=0)
    assert np.all(np.abs(c_rows[:, 1:] - py).max(axis=0) <= 1e-9 * scale)
    assert scale[0] > 1e-6  # the tip force moved the beam


def test_harness_rejects_bad_input(built, tmp_path):
    build, _ = built
    bad = tmp_path / "bad.csv"
    bad.write_text("t,w\n0.0,1.0\n0.0015,nan\n")
    proc = subprocess.run(
        [str(build / "harness"), str(bad), str(tmp_path / "o.csv")], capture_output=True, text=True
    )
    assert proc.returncode == 2 and "row" in proc.stderr
    assert not (tmp_path / "o.csv").exists()


def test_no_heap_and_no_writable_globals(built):
    _, objs = built
    for name, obj in objs.items():
        syms = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
        table = [line.split() for line in syms.splitlines()]
        undefined = {row[-1] for row in table if row[-2] == "U"}
        assert not undefined & {"malloc", "calloc", "realloc", "free"}, name
        writable = [row for row in table if len(row) == 3 and row[1] in "dDbBCGgSsV"]
        assert writable == [], (name, writable)
        if name in LIB_SOURCES:
            exported = [row[2] for row in table if len(row) == 3 and row[1].isupper()]
            assert exported and all(s.startswith("cabledamp_") for s in exported), exported


@pytest.mark.slow
def test_sanitizers_on_the_c_tests_and_harness(fresh, tmp_path):
    build = tmp_path / "asan"
    compile_folder(
        fresh, build, ["-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]
    )
    env = {
        **os.environ,
        "ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0",
        "UBSAN_OPTIONS": "print_stacktrace=1",
    }
    out = run_c_tests(build, env)
    assert "runtime error" not in out and "AddressSanitizer" not in out
    proc = subprocess.run(
        [
            str(build / "harness"),
            str(fresh / "tip_force.csv"),
            str(tmp_path / "o.csv"),
            str(fresh / "closed_loop_reference.csv"),
        ],
        capture_output=True,
        text=True,
        env=env,
    )
    assert proc.returncode == 0 and "runtime error" not in proc.stderr, proc.stderr


@pytest.mark.slow
def test_valgrind_on_the_harness(fresh, built, tmp_path):
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.skip("the valgrind binary is not installed")
    build, _ = built
    proc = run_harness(
        build,
        fresh,
        tmp_path / "v.csv",
        [valgrind, "--error-exitcode=3", "--leak-check=full", "-q"],
    )
    assert proc.returncode == 0, proc.stderr
    assert "closed loop matches the reference" in proc.stdout


@pytest.mark.slow
def test_cmake_configure_build_and_ctest(fresh, tmp_path):
    if shutil.which("cmake") is None:
        pytest.fail("cmake is required to test the generated CMakeLists.txt")
    build = tmp_path / "cmake-build"
    run = {"check": True, "capture_output": True, "text": True}
    subprocess.run(["cmake", "-S", str(fresh), "-B", str(build)], **run)
    subprocess.run(["cmake", "--build", str(build), "-j", "2"], **run)
    proc = subprocess.run(["ctest", "--test-dir", str(build), "--output-on-failure"], **run)
    assert "100% tests passed" in proc.stdout and "out of 2" in proc.stdout


@pytest.mark.slow
def test_cmake_add_subdirectory_links_the_library(fresh, tmp_path):
    project = tmp_path / "app"
    project.mkdir()
    shutil.copytree(fresh, project / "generated")
    (project / "CMakeLists.txt").write_text(
        "cmake_minimum_required(VERSION 3.13)\nproject(app C)\nadd_subdirectory(generated)\n"
        "add_executable(app main.c)\ntarget_link_libraries(app PRIVATE cabledamp)\n"
    )
    (project / "main.c").write_text(
        '#include <stdio.h>\n#include "cabledamp.h"\n'
        "int main(void) {\n  cabledamp_loop_t loop;\n  int k;\n"
        "  cabledamp_loop_init(&loop, 0, 0);\n"
        "  for (k = 0; k < 100; ++k) if (cabledamp_loop_step(&loop, 1.0)) return 1;\n"
        '  printf("%.17g\\n", loop.plant.x[0]);\n  return 0;\n}\n'
    )
    build = tmp_path / "app-build"
    run = {"check": True, "capture_output": True, "text": True}
    subprocess.run(["cmake", "-S", str(project), "-B", str(build)], **run)
    subprocess.run(["cmake", "--build", str(build)], **run)
    out = subprocess.run([str(build / "app")], **run).stdout
    assert np.isfinite(float(out)) and float(out) != 0.0
    assert not (build / "generated" / "cabledamp_tests").exists()  # tests only when top level


# --- regenerating after a model change --------------------------------------------------------
@pytest.mark.slow
def test_regenerate_after_an_effect_and_a_parameter_change(fresh, tmp_path):
    params = load_params()
    changed = dict(params)
    changed.update({"k": params["k"] * 1.15, "tau_c1": 0.004, "tau_c2": 0.003})
    changed.update({"T_a1": 2e-4, "T_a2": 3e-4})
    pfile = tmp_path / "changed.toml"
    pfile.write_text(to_toml(changed))
    out = tmp_path / "changed"
    assert main(["generate", "--params", str(pfile), "--out", str(out)]) == 0
    differ = {p.name for p in out.iterdir() if p.read_bytes() != (fresh / p.name).read_bytes()}
    assert {"plant.c", "plant.h", "controller.c", "cabledamp.c", "parameters.toml"} <= differ
    assert "Makefile" not in differ and "CMakeLists.txt" not in differ
    header = (out / "plant.h").read_text()
    assert "#define CABLEDAMP_PLANT_NX 8" in header and "#define CABLEDAMP_PLANT_NP 23" in header
    assert "/* tau_c1 */" in (out / "cabledamp.c").read_text()
    assert "sign" in (out / "plant.c").read_text()  # the dry-friction term is in the C
    build = tmp_path / "b"
    compile_folder(out, build, ["-O2"])
    run_c_tests(build)
    proc = run_harness(build, out, tmp_path / "cl.csv")
    assert proc.returncode == 0, proc.stdout + proc.stderr


# --- the pieces --------------------------------------------------------------------------------
def test_emit_prefixes_every_public_symbol_and_makes_helpers_static(tmp_path):
    x = ca.SX.sym("x", 2)
    f = ca.Function("cabledamp_demo", [x], [ca.fmax(x[0], 0) ** 2 + ca.sign(x[1])])
    paths = emit.emit_c([f], "demo", tmp_path, defines={"CABLEDAMP_DEMO_N": "2"})
    assert [p.name for p in paths] == ["demo.c", "demo.h"]
    header = paths[1].read_text()
    assert header.startswith("#ifndef CABLEDAMP_DEMO_H") and "#define CABLEDAMP_DEMO_N 2" in header
    obj = tmp_path / "demo.o"
    subprocess.run(
        [CC, *STRICT, "-Wno-unused-parameter", "-c", str(paths[0]), "-o", str(obj)], check=True
    )
    table = [
        line.split()
        for line in subprocess.run(
            ["nm", str(obj)], capture_output=True, text=True, check=True
        ).stdout.splitlines()
    ]
    defined = {row[2]: row[1] for row in table if len(row) == 3}
    assert all(n.startswith("cabledamp_demo") for n in defined)
    assert defined["cabledamp_demo_sq"] == "t" and defined["cabledamp_demo_fmax"] == "t"
    assert defined["cabledamp_demo"] == "T" and defined["cabledamp_demo_casadi_version"] == "T"
    again = tmp_path / "again"
    emit.emit_c([f], "demo", again, defines={"CABLEDAMP_DEMO_N": "2"})
    assert (again / "demo.c").read_bytes() == paths[0].read_bytes()
    with pytest.raises(ValueError, match="cabledamp_"):
        emit.emit_c([ca.Function("demo", [x], [x])], "demo", tmp_path)
    # an MX function whose runtime helpers CasADi emits but does not all use: unused static
    # helpers are dropped, so the strict flags (-Wunused-function) still pass
    z = ca.MX.sym("z", 3)
    A = ca.DM([[1, 2, 0], [0, 1, 3], [4, 0, 1]])
    g = ca.Function("cabledamp_mx", [z], [ca.solve(A, z), ca.norm_2(z) * z])
    mx = emit.emit_c([g], "mx", tmp_path)
    subprocess.run(
        [CC, *STRICT, "-Wno-unused-parameter", "-c", str(mx[0]), "-o", str(tmp_path / "mx.o")],
        check=True,
    )


def test_emit_refuses_another_casadi_version(tmp_path, monkeypatch):
    monkeypatch.setattr(emit.ca, "__version__", "3.6.0")
    x = ca.SX.sym("x")
    with pytest.raises(RuntimeError, match="3.8.2"):
        emit.emit_c([ca.Function("cabledamp_demo", [x], [x])], "demo", tmp_path)
    assert not (tmp_path / "demo.c").exists()


def test_render_is_strict_and_stamps_the_preamble():
    text = render.render("Makefile.j2", {"prefix": "axis_x", "PREFIX": "AXIS_X"})
    assert text.startswith("# generated by cabledamp from template Makefile.j2 — do not edit\n")
    assert "$(O)/libaxis_x.a" in text and "$(O)/axis_x_tests:" in text
    with pytest.raises(jinja2.UndefinedError):
        render.render("Makefile.j2", {})
    with pytest.raises(jinja2.UndefinedError):
        render.render("cabledamp.h.j2", {"Ts_c": "0.001"})
    assert "cabledamp.h.j2" in render.template_names()


@pytest.mark.slow
def test_plant_step_is_rk4_over_ts_on_other_parameters():
    from scipy.integrate import solve_ivp

    params = other_stand(Ts=5e-4)
    model = build_model(params)
    src = build_sources(params, Options(substeps=3))
    pv = param_values(model, params)
    rng = np.random.default_rng(3)
    x = rng.normal(scale=[1e-3, 0.05, 0.05, 0.05, 1.0, 1.0])
    u, d = [2.0, -1.5], [1e-4, 0.0, 3.0]
    # the emitted form (calls of the split right-hand side) gives the bits of the inlined RK4
    ref = rk4_step(plant_ode(model), 3)(x, u, d, pv, 5e-4)
    assert np.array_equal(np.array(src.plant.step(x, u, d, pv)), np.array(ref))
    # and it is a fourth-order method: the error of one step against an accurate solution
    # falls by about 2**5 when the step is halved
    ode = plant_ode(model)

    def f(_t, z):
        return np.array(ode(z, u, d, pv)).ravel()

    errors = []
    for h in (4e-3, 2e-3):
        exact = solve_ivp(f, (0.0, h), x, method="DOP853", rtol=1e-13, atol=1e-15).y[:, -1]
        one = np.array(rk4_step(ode, 1)(x, u, d, pv, h)).ravel()
        errors.append(np.abs(one - exact).max())
    assert 24.0 < errors[0] / errors[1] < 40.0, errors
    A, B, E = src.plant.linearization(x, u, d, pv)
    assert A.is_dense() and B.is_dense() and E.is_dense()
    assert src.controller.Ts == 5e-4


def _casadi_bodies(source: str) -> dict[str, str]:
    """{function name: C body} of a CasADi file (each body follows its ``/* name:(...) */``)."""
    out = {}
    for m in re.finditer(r"^/\* (\w+):\(.*?\n^static int (casadi_f\d+)\(", source, re.M | re.S):
        end = source.index("\n}\n", m.end())
        out[m.group(1)] = (m.group(2), source[m.end() : end])
    return out


def test_the_step_calls_one_right_hand_side():
    bodies = _casadi_bodies((CHECKED_IN / "plant.c").read_text())
    header = (CHECKED_IN / "plant.h").read_text()
    substeps = int(re.search(r"#define CABLEDAMP_PLANT_SUBSTEPS (\d+)", header).group(1))
    stage, par = bodies["cabledamp_plant_ode_stage"], bodies["cabledamp_plant_ode_parametric"]
    step, ode = bodies["cabledamp_plant_step"][1], bodies["cabledamp_plant_ode"][1]
    # the step holds one body of the right-hand side and calls it once per RK4 stage, the
    # parameter-only part once, and computes no geometry of its own
    assert len(re.findall(rf"\b{stage[0]}\(", step)) == 4 * substeps
    assert len(re.findall(rf"\b{par[0]}\(", step)) == 1
    assert not re.search(r"\b(sqrt|atan|cos|sin)\(", step)
    # cabledamp_plant_ode on its own is one body (the fastest form for a single evaluation)
    assert re.search(r"\batan\(", ode) and not re.search(r"\bcasadi_f\d+\(", ode)
    # the rest geometry of Eq. (4) is parameter-only: its atan calls are in `par`, not per stage
    assert re.search(r"\batan\(", par[1])


@pytest.mark.parametrize(
    "effects",
    [
        (),
        ("coulomb_friction", "cable_slack"),
        ("actuator_lag", "measurement_delay", "second_beam_mode"),
    ],
)
def test_split_right_hand_side_gives_the_bits_of_the_inlined_one(effects):
    from cabledamp.derivation.effects import with_effects
    from cabledamp.derivation.model import paper_model
    from cabledamp.numerics.casadi_functions import parametric_split

    params = load_params()
    params.update(
        {"tau_c1": 0.02, "tau_c2": 0.03, "cable_slack": 1.0, "T_a1": 1e-3, "T_a2": 2e-3}
        | {"tau_d": 1e-3, "m_2": 0.1, "k_2": 1e4, "b_2": 1.0}
    )
    model = with_effects(paper_model(), list(effects))
    ode = plant_ode(model)
    split = parametric_split(ode)
    calls, inlined = rk4_step(ode, 2, split=split), rk4_step(ode, 2)
    parametric, stage = split
    pv = np.array(param_values(model, params))
    rng = np.random.default_rng(11)
    for k in range(20):
        x = rng.normal(size=len(model.states)) * 1e-2
        if k % 4 == 0:
            x[3:6] = 0.0  # at standstill, where sign() switches
        u, d = rng.normal(size=2) * 3.0, rng.normal(size=3) * [1e-3, 0.05, 20.0]
        assert np.array_equal(
            np.array(calls(x, u, d, pv, 1e-3)), np.array(inlined(x, u, d, pv, 1e-3))
        )
        xdot = stage(x, u, d, pv, parametric(pv))
        assert np.array_equal(np.array(xdot), np.array(ode(x, u, d, pv)))


@pytest.mark.slow
def test_report_section_on_other_parameters(tmp_path):
    from cabledamp.reports.codegen import codegen_section

    md = codegen_section(other_stand(Ts=5e-4, F_pre=25.0), tmp_path)
    assert "| overall | pass |" in md and " 0 failed" in md
    assert "| sample time CABLEDAMP_TS | 0.0005 s |" in md
    assert "closed loop matches the reference" in md
    assert (tmp_path / "codegen_closed_loop.png").stat().st_size > 10_000


@pytest.mark.slow
def test_the_c_tests_pass_on_a_lighter_lagged_stand(tmp_path):
    """The folder of a stand unlike the paper's (a softer, lighter beam at 9.6 Hz, weaker drives,
    current-loop lags, as `cabledamp commission` corrects one): its own C tests pass, the
    dropouts in motion included (the feedback returns over a ramp, no current at a bound)."""
    from cabledamp.codegen.generate import generate

    params = dict(load_params())
    params.update(m=1.018, k=3734.6, b=0.694, k_L=16551.0, b_L=161.0, I_1=7.39e-4, I_2=1.255e-3)
    params.update(b_M1=0.0308, k_t1=0.1739, k_t2=0.1792, y_1=0.3908, y_2=0.2032)
    params.update(dx_1=0.426, dx_2=0.4529, T_a1=1.59e-3, T_a2=2.34e-3)
    out = tmp_path / "lagged"
    assert generate(params, out).written
    compile_folder(out, tmp_path / "build", [])
    run_c_tests(tmp_path / "build")  # every check passed, none failed
