"""Shared signals, references and tolerances of the FMU tests (see test_fmu.py for the
tolerances' reasons)."""

from __future__ import annotations

import numpy as np

from cabledamp.derivation.effects import build_model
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
    """`simulate` over each step with the inputs held at the step's start (FMI's input hold)."""
    model = build_model(params)
    xs = [np.asarray(x0, float)]
    for k in range(len(t) - 1):
        tr = simulate(
            params,
            t[k : k + 2],
            np.vstack([u[k], u[k]]),
            np.vstack([d[k], d[k]]),
            x0=xs[-1],
            model=model,
            substeps=substeps,
        )
        xs.append(tr.states[-1])
    return np.array(xs)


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
