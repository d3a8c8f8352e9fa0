# ruff: noqa: E501  (the C timing driver below keeps its statements on one line each)
"""Speed of the generated C against CasADi's Python API, a numpy right-hand side and hand-written C.

    .venv/bin/python benchmarks/bench_codegen.py [--params P] [--repeat 5]

Generates the folder for the parameter set into a temporary directory, compiles the generated
plant and controller with ``-O2`` together with ``benchmarks/reference_plant.c`` (the same
equations written by hand) and a timing driver, and reports ns per call of
``cabledamp_plant_ode``, one ``cabledamp_plant_step`` (RK4, the generated sub-steps over T_s),
``cabledamp_plant_linearization`` and ``cabledamp_controller_step``; the same evaluations through
CasADi's Python API (``Function.__call__`` on numpy arrays); a numpy right-hand side
(``sympy.lambdify`` of the model value, common subexpressions shared) with a numpy RK4; and the
hand-written C.  Stack bytes per function come from ``gcc -fstack-usage`` (the public wrapper
plus the deepest chain of CasADi bodies it calls), work-array bytes from the generated ``*_SZ_*`` macros.
Prints the Markdown tables and writes them to benchmarks/results/codegen.md.

A second table compares the form of the generated step with the form it had before: ``plant.c``
re-emitted with the RK4 stages inlined (`rk4_step` without a split; byte for byte the earlier
file), the generated one (`parametric_split`: the parameter-only part once per call, one call of
the right-hand side per stage), and a variant with ``cabledamp_plant_ode`` as calls too.  It gives lines and bytes of ``plant.c``, the ``.text`` bytes of
``plant.o`` at -O2, and the instructions per call of ``cabledamp_plant_ode`` and
``cabledamp_plant_step`` (and of the hand-written C), counted by valgrind's callgrind over 1000
calls with libm included, so they do not depend on the load of the machine, and the ``atan``,
``cos`` and ``sqrt`` calls one step evaluates (read from the C: each body and the bodies it calls).  Skipped when
valgrind is not installed.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
import timeit
from pathlib import Path

import casadi as ca
import numpy as np
import results_file
import sympy as sp

from cabledamp.codegen.emit import emit_c
from cabledamp.codegen.generate import generate
from cabledamp.codegen.reference_data import initial_state
from cabledamp.codegen.sources import build_sources
from cabledamp.derivation.effects import param_values
from cabledamp.derivation.parameters import load_params
from cabledamp.numerics.casadi_functions import (
    linearization,
    parametric_split,
    plant_ode,
    plant_output,
    rk4_step,
)
from cabledamp.numerics.plant_functions import LIN_NAME, ODE_NAME, OUTPUT_NAME, STEP_NAME

HERE = Path(__file__).resolve().parent

DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <time.h>
#include "cabledamp.h"

void reference_plant_ode(const double *x, const double *u, const double *d, const double *p, double *xdot);
void reference_plant_step(const double *x, const double *u, const double *d, const double *p, double h,
                          int substeps, double *x_next);

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

/* Best-of-REPEAT ns per call of A and of B, measured in alternation so load affects both. */
#define PAIR(label_a, label_b, N, BODY_A, BODY_B)                              \
    do {                                                                       \
        double best_a = 1e30, best_b = 1e30, t0, dt;                           \
        int rep_, k_;                                                          \
        for (rep_ = 0; rep_ < REPEAT; ++rep_) {                                \
            t0 = now();                                                        \
            for (k_ = 0; k_ < (N); ++k_) {                                     \
                x[0] = x0[0] * (1.0 + 1e-9 * (k_ & 7));                        \
                BODY_A;                                                        \
            }                                                                  \
            dt = (now() - t0) / (N);                                           \
            if (dt < best_a) best_a = dt;                                      \
            t0 = now();                                                        \
            for (k_ = 0; k_ < (N); ++k_) {                                     \
                x[0] = x0[0] * (1.0 + 1e-9 * (k_ & 7));                        \
                BODY_B;                                                        \
            }                                                                  \
            dt = (now() - t0) / (N);                                           \
            if (dt < best_b) best_b = dt;                                      \
        }                                                                      \
        printf("%s %.1f\n%s %.1f\n", label_a, 1e9 * best_a, label_b, 1e9 * best_b); \
    } while (0)

int main(void) {
    cabledamp_plant_t pl;
    cabledamp_controller_t c;
    double x[CABLEDAMP_PLANT_NX], x0[CABLEDAMP_PLANT_NX], xdot[CABLEDAMP_PLANT_NX], xr[CABLEDAMP_PLANT_NX];
    double A[CABLEDAMP_PLANT_NX * CABLEDAMP_PLANT_NX], B[CABLEDAMP_PLANT_NX * CABLEDAMP_PLANT_NU];
    double E[CABLEDAMP_PLANT_NX * CABLEDAMP_PLANT_ND];
    double u[2] = {U0, U1}, d[3] = {0.0, 0.0, 0.5}, y[4], uc[2], dev = 0.0, sink = 0.0;
    int i;
    for (i = 0; i < CABLEDAMP_PLANT_NX; ++i) x0[i] = cabledamp_x0[i] + 1e-3 * (i + 1) * (i < 3 ? 0.01 : 1.0);
    for (i = 0; i < CABLEDAMP_PLANT_NX; ++i) x[i] = x0[i];
    cabledamp_plant_init(&pl, 0, x0);
    cabledamp_controller_init(&c, 0);
    cabledamp_plant_rhs(&pl, u, d, xdot);
    reference_plant_ode(x0, u, d, cabledamp_default_p, xr);
    for (i = 0; i < CABLEDAMP_PLANT_NX; ++i) dev = fabs(xdot[i] - xr[i]) > dev ? fabs(xdot[i] - xr[i]) : dev;
    printf("reference_deviation_ode %.3g\n", dev);
    PAIR("generated_ode", "reference_ode", 100000, { pl.x[0] = x[0]; cabledamp_plant_rhs(&pl, u, d, xdot); sink += xdot[3]; }, { reference_plant_ode(x, u, d, cabledamp_default_p, xr); sink += xr[3]; });
    PAIR("generated_step", "reference_step", 20000, { pl.x[0] = x[0]; pl.arg[0] = pl.x; cabledamp_plant_step(pl.arg, pl.res, pl.iw, pl.w, 0); sink += pl.x_next[3]; }, { reference_plant_step(x, u, d, cabledamp_default_p, CABLEDAMP_PLANT_TS, CABLEDAMP_PLANT_SUBSTEPS, xr); sink += xr[3]; });
    PAIR("generated_linearization", "generated_controller", 50000, { pl.x[0] = x[0]; cabledamp_plant_linearize(&pl, u, d, A, B, E); sink += A[3]; }, { y[0] = x[0]; y[1] = x[1]; y[2] = x[2]; y[3] = 0.0; cabledamp_controller_init(&c, 0); cabledamp_controller_update(&c, y, uc); sink += uc[0]; });
    /* the step's wrapper arrays were set by cabledamp_plant_advance's helper */
    pl.x[0] = x0[0];
    cabledamp_plant_advance(&pl, u, d);
    reference_plant_step(x0, u, d, cabledamp_default_p, CABLEDAMP_PLANT_TS, CABLEDAMP_PLANT_SUBSTEPS, xr);
    dev = 0.0;
    for (i = 0; i < CABLEDAMP_PLANT_NX; ++i) dev = fabs(pl.x[i] - xr[i]) > dev ? fabs(pl.x[i] - xr[i]) : dev;
    printf("reference_deviation_step %.3g\n", dev);
    printf("sink %g\n", sink);
    return 0;
}
"""


COUNT_DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "cabledamp.h"

void reference_plant_ode(const double *x, const double *u, const double *d, const double *p, double *xdot);
void reference_plant_step(const double *x, const double *u, const double *d, const double *p, double h,
                          int substeps, double *x_next);

int main(int argc, char **argv) {
    cabledamp_plant_t pl;
    double x0[CABLEDAMP_PLANT_NX], xr[CABLEDAMP_PLANT_NX], u[2] = {U0, U1}, d[3] = {0.0, 0.0, 0.5}, sink = 0.0;
    int i, k, n = argc > 2 ? atoi(argv[2]) : 1000;
    for (i = 0; i < CABLEDAMP_PLANT_NX; ++i) x0[i] = cabledamp_x0[i] + 1e-3 * (i + 1) * (i < 3 ? 0.01 : 1.0);
    cabledamp_plant_init(&pl, 0, x0);
    pl.arg[0] = pl.x; pl.arg[1] = u; pl.arg[2] = d; pl.arg[3] = pl.p;
    for (k = 0; k < n; ++k) {
        pl.x[0] = x0[0] * (1.0 + 1e-9 * (k & 7));
        if (!strcmp(argv[1], "ode")) { pl.res[0] = xr; cabledamp_plant_ode(pl.arg, pl.res, pl.iw, pl.w, 0); }
        else if (!strcmp(argv[1], "step")) { pl.res[0] = xr; cabledamp_plant_step(pl.arg, pl.res, pl.iw, pl.w, 0); }
        else if (!strcmp(argv[1], "reference_ode")) reference_plant_ode(pl.x, u, d, pl.p, xr);
        else reference_plant_step(pl.x, u, d, pl.p, CABLEDAMP_PLANT_TS, CABLEDAMP_PLANT_SUBSTEPS, xr);
        sink += xr[3];
    }
    printf("%g\n", sink);
    return 0;
}
"""
COUNTED = {
    "ode": "cabledamp_plant_ode",
    "step": "cabledamp_plant_step",
    "reference_ode": "reference_plant_ode",
    "reference_step": "reference_plant_step",
}


def emit_plant(src, folder: Path, form: str) -> None:
    """Re-emit ``plant.c``/``plant.h`` with the step (and right-hand side) in another form.

    ``inline``: the RK4 stages inlined, the right-hand side as translated (the earlier form, byte
    for byte); ``all calls``: also ``cabledamp_plant_ode`` as calls of the split right-hand side.
    """
    ode = plant_ode(src.model, ODE_NAME)
    Ts, n = src.plant.Ts, src.plant.substeps
    if form == "inline":
        functions = [ode, rk4_step(ode, n, STEP_NAME, h=Ts)]
    else:
        parametric, stage = parametric_split(ode)
        x, u, d, p = ode.sx_in()
        q = parametric.call([p], False, True)[0]
        xdot = stage.call([x, u, d, p, q], False, True)[0]
        ode_calls = ca.Function(ODE_NAME, [x, u, d, p], [xdot], ode.name_in(), ode.name_out())
        functions = [ode_calls, rk4_step(ode, n, STEP_NAME, split=(parametric, stage), h=Ts)]
    header = (folder / "plant.h").read_text()
    defines = dict(re.findall(r"#define (CABLEDAMP_PLANT_\w+) (\S+)", header))
    functions.append(linearization(src.model, LIN_NAME))
    functions.append(plant_output(src.model, OUTPUT_NAME))
    emit_c(functions, "plant", folder, defines=defines)


def text_bytes(obj: Path) -> int:
    """Bytes of the ``.text`` sections of an object file (``size -A``)."""
    out = subprocess.run(["size", "-A", str(obj)], check=True, capture_output=True, text=True)
    return sum(int(m.group(1)) for m in re.finditer(r"^\.text\S*\s+(\d+)", out.stdout, re.M))


def compile_folder(folder: Path, out: Path, cc: str, flags: list[str] | None = None) -> list[str]:
    """Object files of the generated plant, controller and embedding API (-O2)."""
    objs = []
    for name, extra in (
        ("plant.c", ["-Wno-unused-parameter"]),
        ("controller.c", ["-Wno-unused-parameter"]),
        ("cabledamp_controller.c", []),
        ("cabledamp.c", []),
    ):
        obj = out / (name[:-2] + ".o")
        cmd = [cc, "-std=c99", "-O2", *(flags or []), *extra, "-c", str(folder / name)]
        subprocess.run([*cmd, "-o", str(obj)], check=True, cwd=out)
        objs.append(str(obj))
    return objs


def count_instructions(folder: Path, tmp: Path, cc: str, u_pre: np.ndarray) -> dict[str, int]:
    """Instructions per call (callgrind, 1000 calls, libm included) and code size of a folder."""
    tmp.mkdir()
    objs = compile_folder(folder, tmp, cc)
    (tmp / "count.c").write_text(COUNT_DRIVER)
    exe = tmp / "count"
    subprocess.run(
        [
            cc,
            "-std=c99",
            "-O2",
            f"-DU0={float(u_pre[0])!r}",
            f"-DU1={float(u_pre[1])!r}",
            "-I",
            str(folder),
            str(tmp / "count.c"),
            *objs,
            str(HERE / "reference_plant.c"),
            "-lm",
            "-o",
            str(exe),
        ],
        check=True,
    )
    plant_c = (folder / "plant.c").read_bytes()
    out = {
        "lines": plant_c.count(b"\n"),
        "bytes": len(plant_c),
        "text": text_bytes(tmp / "plant.o"),
        "libm": libm_calls(plant_c.decode(), "cabledamp_plant_step"),
    }
    n = 1000
    for what, fn in COUNTED.items():
        cg = tmp / f"{what}.callgrind"
        subprocess.run(
            [
                "valgrind",
                "--tool=callgrind",
                f"--callgrind-out-file={cg}",
                f"--toggle-collect={fn}",
                str(exe),
                what,
                str(n),
            ],
            check=True,
            capture_output=True,
        )
        m = re.search(r"^(?:summary|totals):\s+(\d+)", cg.read_text(), re.M)
        out[what] = round(int(m.group(1)) / n) if m else 0
    return out


def step_form_table(src, folder: Path, tmp: Path, cc: str, u_pre: np.ndarray) -> list[str]:
    """Markdown rows: the step's earlier inlined form, the generated one, and all calls."""
    counts = {}
    for form in ("inline", "all calls"):
        other = tmp / form.replace(" ", "-")
        shutil.copytree(folder, other)
        emit_plant(src, other, form)
        counts[form] = count_instructions(other, tmp / f"count-{other.name}", cc, u_pre)
    counts["generated"] = count_instructions(folder, tmp / "count-generated", cc, u_pre)
    rows = [
        "| `plant.c` | lines | bytes | `.text` of `plant.o` -O2 [B] | `cabledamp_plant_ode` "
        "[instructions] | `cabledamp_plant_step` [instructions] | atan / cos / sqrt per step |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    labels = {
        "inline": "before: RK4 stages inlined",
        "generated": "now: step as calls, `cabledamp_plant_ode` one body",
        "all calls": "variant: `cabledamp_plant_ode` as calls too",
    }
    for form, label in labels.items():
        c = counts[form]
        rows.append(
            f"| {label} | {c['lines']:,} | {c['bytes']:,} | {c['text']:,} | {c['ode']:,} | "
            f"{c['step']:,} | {c['libm']} |"
        )
    ref = counts["generated"]
    rows.append(
        f"| hand-written C | — | — | — | {ref['reference_ode']:,} | {ref['reference_step']:,} | — |"
    )
    return rows


def stack_usage(su_files: list[Path]) -> dict[str, int]:
    """{function: bytes} from gcc's -fstack-usage output (clones such as ``.constprop`` merged)."""
    out: dict[str, int] = {}
    for su in su_files:
        for line in su.read_text().splitlines():
            m = re.match(r".*:\d+:\d+:([\w.]+)\s+(\d+)\s+\w+", line)
            if m:
                name = m.group(1).split(".")[0]
                out[name] = max(out.get(name, 0), int(m.group(2)))
    return out


def casadi_bodies(source: str) -> dict[str, tuple[str, str]]:
    """{function name: (``casadi_fN``, C body)} of a CasADi file (a body follows its comment)."""
    out = {}
    pattern = r"^/\* (\w+):\(.*?\n^static int (casadi_f\d+)\("
    for m in re.finditer(pattern, source, re.M | re.S):
        out[m.group(1)] = (m.group(2), source[m.end() : source.index("\n}\n", m.end())])
    return out


def call_stack(source: str, prefix: str, stack: dict[str, int]) -> dict[str, int]:
    """{public function: bytes of its deepest call chain} in one CasADi file."""
    bodies = dict(casadi_bodies(source).values())

    def depth(f: str) -> int:
        callees = set(re.findall(r"\b(casadi_f\d+)\(", bodies[f])) - {f}
        own = stack.get(f"{prefix}_{f[len('casadi_') :]}", 0)
        return own + max((depth(c) for c in callees), default=0)

    return {name: stack.get(name, 0) + depth(f) for name, (f, _) in casadi_bodies(source).items()}


def libm_calls(source: str, name: str, funcs: tuple[str, ...] = ("atan", "cos", "sqrt")) -> str:
    """``atan / cos / sqrt`` calls one call of ``name`` evaluates (its body and what it calls)."""
    bodies = dict(casadi_bodies(source).values())
    fn = casadi_bodies(source)[name][0]

    def count(f: str) -> np.ndarray:
        body = bodies[f]
        own = np.array([len(re.findall(rf"\b{m}\(", body)) for m in funcs])
        calls = re.findall(r"\b(casadi_f\d+)\(", body)
        return own + sum((count(c) for c in calls if c != f), np.zeros(len(funcs), int))

    return " / ".join(str(int(v)) for v in count(fn))


def best_ns(fn, number: int, repeat: int) -> float:
    return 1e9 * min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def bench_inputs(src, params) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(p, x0, u_pre, d): the parameter vector, a state near the operating point, the
    controller's first currents there and the disturbances every timing uses."""
    pv = np.array(param_values(src.model, params))
    x0 = initial_state(src)
    x0 = x0 + 1e-3 * np.arange(1, len(x0) + 1) * np.where(np.arange(len(x0)) < 3, 0.01, 1.0)
    u_pre = np.array(src.controller.step([x0[0], x0[1], x0[2], 0.0], src.controller.s0)[0]).ravel()
    return pv, x0, u_pre, np.array([0.0, 0.0, 0.5])


def build_driver(folder: Path, tmp: Path, cc: str, repeat: int, u_pre: np.ndarray) -> Path:
    """Compile the generated folder (with -fstack-usage), the hand-written C and the timing
    driver into tmp; the driver's executable."""
    (tmp / "bench.c").write_text(DRIVER)
    objs = compile_folder(folder, tmp, cc, ["-fstack-usage"])
    ref_obj = tmp / "reference_plant.o"
    subprocess.run(
        [
            cc,
            "-std=c99",
            "-O2",
            "-fstack-usage",
            "-c",
            str(HERE / "reference_plant.c"),
            "-o",
            str(ref_obj),
        ],
        check=True,
        cwd=tmp,
    )
    exe = tmp / "bench"
    subprocess.run(
        [
            cc,
            "-std=c99",
            "-O2",
            f"-DREPEAT={repeat}",
            f"-DU0={float(u_pre[0])!r}",
            f"-DU1={float(u_pre[1])!r}",
            "-I",
            str(folder),
            str(tmp / "bench.c"),
            *objs,
            str(ref_obj),
            "-lm",
            "-o",
            str(exe),
        ],
        check=True,
    )
    return exe


def c_measurements(
    params, src, cc: str, repeat: int, u_pre: np.ndarray
) -> tuple[dict[str, float], dict[str, int], dict[str, int], list[str]]:
    """Generate and compile the folder in a temporary directory and run the driver: (ns per
    call and deviations, stack bytes per function, ``*_SZ_*`` macros, step-form rows)."""
    with tempfile.TemporaryDirectory(prefix="cabledamp-bench-") as tmp_name:
        tmp = Path(tmp_name)
        folder = tmp / "generated"
        generate(params, folder)
        exe = build_driver(folder, tmp, cc, repeat, u_pre)
        lines = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
        c = {k: float(v) for k, v in (line.split() for line in lines.splitlines())}
        stack = stack_usage(sorted(tmp.glob("*.su")))
        chains = {
            **call_stack((folder / "plant.c").read_text(), "cabledamp_plant", stack),
            **call_stack((folder / "controller.c").read_text(), "cabledamp_controller", stack),
        }
        header = (folder / "plant.h").read_text() + (folder / "controller.h").read_text()
        macros = {
            m.group(1): int(m.group(2)) for m in re.finditer(r"#define (\w+_SZ_\w+) (\d+)", header)
        }
        form_rows = step_form_table(src, folder, tmp, cc, u_pre) if shutil.which("valgrind") else []
    return c, chains, macros, form_rows


def casadi_timings(src, x0, u_pre, d, pv, repeat: int) -> dict[str, float]:
    """ns per call through CasADi's Python API."""
    ode, step, lin, ctrl = (
        src.plant.ode,
        src.plant.step,
        src.plant.linearization,
        src.controller.step,
    )
    y0 = np.array([x0[0], x0[1], x0[2], 0.0])
    s0 = np.array(src.controller.s0)
    return {
        "ode": best_ns(lambda: ode(x0, u_pre, d, pv), 2000, repeat),
        "step": best_ns(lambda: step(x0, u_pre, d, pv), 2000, repeat),
        "lin": best_ns(lambda: lin(x0, u_pre, d, pv), 2000, repeat),
        "ctrl": best_ns(lambda: ctrl(y0, s0), 2000, repeat),
    }


def numpy_timings(src, x0, u_pre, d, pv, repeat: int) -> tuple[dict[str, float], float]:
    """ns per call of the numpy right-hand side (lambdify of the model value) and its RK4
    step, and the largest deviation of that right-hand side from CasADi's."""
    model = src.model
    syms = list(model.states) + list(model.inputs) + list(model.disturbances) + list(model.params)
    f_np = sp.lambdify(syms, list(model.rhs()), modules="numpy", cse=True)
    args_np = [*x0, *u_pre, *d, *pv]

    def rhs_np(x: np.ndarray) -> np.ndarray:
        return np.array(f_np(*x, *args_np[len(x0) :]))

    def step_np(x: np.ndarray) -> np.ndarray:
        h = src.plant.Ts / src.plant.substeps
        z = x
        for _ in range(src.plant.substeps):
            k1 = rhs_np(z)
            k2 = rhs_np(z + h / 2 * k1)
            k3 = rhs_np(z + h / 2 * k2)
            k4 = rhs_np(z + h * k3)
            z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return z

    dev_np = float(np.max(np.abs(rhs_np(x0) - np.array(src.plant.ode(x0, u_pre, d, pv)).ravel())))
    npy = {
        "ode": best_ns(lambda: rhs_np(x0), 2000, repeat),
        "step": best_ns(lambda: step_np(x0), 200, repeat),
    }
    return npy, dev_np


def timing_rows(
    src, c: dict[str, float], py: dict[str, float], npy: dict[str, float], chains, macros
) -> list[tuple]:
    """(function, generated, hand-written, CasADi Python, numpy, stack, work bytes) per row."""

    def work_bytes(fn: str) -> int:
        m = {k: macros[f"{fn}_SZ_{k}"] for k in ("ARG", "RES", "IW", "W")}
        return 8 * (m["ARG"] + m["RES"]) + 8 * m["IW"] + 8 * m["W"]

    def row(label: str, fn: str, gen: str, ref: str | None, pyk: str, npk: str | None) -> tuple:
        return (
            label,
            c[gen],
            None if ref is None else c[ref],
            py[pyk],
            None if npk is None else npy[npk],
            str(chains[fn]),
            work_bytes(fn),
        )

    step = f"`cabledamp_plant_step` (RK4, {src.plant.substeps} sub-steps)"
    return [
        row(
            "`cabledamp_plant_ode`",
            "cabledamp_plant_ode",
            "generated_ode",
            "reference_ode",
            "ode",
            "ode",
        ),
        row(step, "cabledamp_plant_step", "generated_step", "reference_step", "step", "step"),
        row(
            "`cabledamp_plant_linearization`",
            "cabledamp_plant_linearization",
            "generated_linearization",
            None,
            "lin",
            None,
        ),
        row(
            "`cabledamp_controller_step`",
            "cabledamp_controller_step",
            "generated_controller",
            None,
            "ctrl",
            None,
        ),
    ]


def table_lines(
    rows: list[tuple], c: dict[str, float], dev_np: float, form_rows: list[str]
) -> list[str]:
    """The timing table, the deviations and (with valgrind) the step-form table."""

    def fmt(v: float | None) -> str:
        return "—" if v is None else f"{v:,.0f}" if v >= 100 else f"{v:.1f}"

    out = [
        "| function | generated C -O2 [ns] | hand-written C -O2 [ns] | generated / hand | "
        "CasADi Python [ns] | numpy lambdify [ns] | stack [B] | work arrays [B] |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, gen, ref, pyv, npv, st, wb in rows:
        ratio = "—" if ref is None else f"{gen / ref:.2f}"
        out.append(
            f"| {name} | {fmt(gen)} | {fmt(ref)} | {ratio} | {fmt(pyv)} | {fmt(npv)} | {st} | {wb} |"
        )
    out += [
        "",
        f"hand-written vs generated: max |xdot difference| = {c['reference_deviation_ode']:.2g}, "
        f"max |x_next difference| = {c['reference_deviation_step']:.2g}; "
        f"numpy vs CasADi rhs: {dev_np:.2g}",
    ]
    if form_rows:
        out += ["", *form_rows]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=None)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--cc", default="cc")
    args = ap.parse_args()
    params = load_params(args.params)
    src = build_sources(params)
    pv, x0, u_pre, d = bench_inputs(src, params)
    c, chains, macros, form_rows = c_measurements(params, src, args.cc, args.repeat, u_pre)
    py = casadi_timings(src, x0, u_pre, d, pv, args.repeat)
    npy, dev_np = numpy_timings(src, x0, u_pre, d, pv, args.repeat)
    lines = table_lines(timing_rows(src, c, py, npy, chains, macros), c, dev_np, form_rows)
    print("\n".join(lines))
    path = results_file.write("codegen", "Speed of the generated C", lines)
    print(f"written {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
