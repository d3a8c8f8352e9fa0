"""Shared signals, references and tolerances of the FMU tests (see test_fmu.py for the
tolerances' reasons)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cabledamp.numerics.simulate import simulate

H = 1e-3  # communication / output step [s]
T_PLANT = 0.5
CS_TOL = 1e-9
ME_TOL = 1e-5
ME_RTOL = 1e-9
PLANT_INPUTS = ("i1", "i2", "x", "xd", "w")


def plant_signals(t):
    """Currents (N x 2) and disturbances [x, xd, w] (N x 3): smooth, several frequencies."""
    i1 = 0.5 + 0.4 * np.sin(2 * np.pi * 7 * t)
    i2 = -0.5 - 0.3 * np.sin(2 * np.pi * 11 * t + 0.4)
    x = 1e-4 * np.sin(2 * np.pi * 5 * t)
    xd = 1e-4 * 2 * np.pi * 5 * np.cos(2 * np.pi * 5 * t)
    w = 0.5 * np.sin(2 * np.pi * 13 * t)
    return np.column_stack([i1, i2]), np.column_stack([x, xd, w])


def held_reference(params, t, u, d, x0, substeps=10):
    """`simulate` with the inputs held over each step at its start (FMI's input hold)."""
    return simulate(params, t, u, d, x0=np.asarray(x0, float), substeps=substeps, hold=True).states


def table(t, columns, names, steps=False):
    """An FMPy input table; steps=True holds each value until the next sample (input events)."""
    if steps:
        tt = np.repeat(t, 2)[1:-1]
        values = [np.repeat(c[:-1], 2) for c in columns]
    else:
        tt, values = t, list(columns)
    tab = np.zeros(len(tt), dtype=[("time", float)] + [(n, float) for n in names])
    tab["time"] = tt
    for n, v in zip(names, values, strict=True):
        tab[n] = v
    return tab


def at_grid(result, t, name):
    """ME results carry event instants twice; the first value at each grid time."""
    idx = [int(np.flatnonzero(np.isclose(result["time"], tk, rtol=0, atol=1e-12))[0]) for tk in t]
    return np.asarray(result[name])[idx]


def rel_err(a, b, scale):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / scale)


def model_exchange(path: object, **options: object) -> np.ndarray:
    """FMPy's Model Exchange run with CVode at ``ME_RTOL`` (the other options as given)."""
    from fmpy import simulate_fmu

    return simulate_fmu(
        str(path), fmi_type="ModelExchange", solver="CVode", relative_tolerance=ME_RTOL, **options
    )


def compiled_controller(src: Path, lib: Path):
    """A controller.c (CasADi's ``cabledamp_controller_step``) compiled as a shared library:
    step(y, s) -> (u, s_next, fault), called through ctypes."""
    import ctypes
    import os
    import subprocess

    cc = os.environ.get("CC", "cc")
    subprocess.run(
        [cc, "-std=c99", "-O2", "-fPIC", "-shared", str(src), "-o", str(lib), "-lm"], check=True
    )
    dll = ctypes.CDLL(str(lib))
    ll, dbl = ctypes.c_longlong, ctypes.c_double
    sz = [ll() for _ in range(4)]
    dll.cabledamp_controller_step_work(*[ctypes.byref(v) for v in sz])
    n_arg, n_res, n_iw, n_w = (max(int(v.value), 1) for v in sz)
    PD = ctypes.POINTER(dbl)

    def step(y, s):
        y_c = (dbl * 4)(*y)
        s_c = (dbl * len(s))(*s)
        u_c, sn_c, f_c = (dbl * 2)(), (dbl * len(s))(), (dbl * 2)()
        arg = (PD * n_arg)(ctypes.cast(y_c, PD), ctypes.cast(s_c, PD))
        res = (PD * n_res)(ctypes.cast(u_c, PD), ctypes.cast(sn_c, PD), ctypes.cast(f_c, PD))
        iw, w = (ll * n_iw)(), (dbl * n_w)()
        assert dll.cabledamp_controller_step(arg, res, iw, w, 0) == 0
        return np.array(u_c[:]), np.array(sn_c[:]), np.array(f_c[:])

    return step


def rebuilt_by_fmpy(fmu: Path, model_identifier: str, work: Path) -> tuple[Path, Path]:
    """The FMU unzipped into work/fmu with its binary rebuilt from sources/ by FMPy's CMake
    build: (unzipped folder, the rebuilt binary)."""
    from fmpy import extract
    from fmpy.build import build_platform_binary

    unzipped = work / "fmu"
    extract(str(fmu), str(unzipped))
    binary = unzipped / "binaries" / "linux64" / f"{model_identifier}.so"
    binary.unlink()
    (work / "build").mkdir()
    build_platform_binary(str(unzipped), build_dir=work / "build")
    assert binary.is_file()
    return unzipped, binary
