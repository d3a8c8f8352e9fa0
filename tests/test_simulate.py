"""The simulator on a sample grid: chunked steps, staged inputs, forward sensitivities."""

from __future__ import annotations

import tomllib

import casadi
import numpy as np
import pytest

from cabledamp.derivation.effects import build_model, param_values, with_effects
from cabledamp.derivation.model import paper_model
from cabledamp.derivation.parameters import load_params, validate
from cabledamp.numerics.casadi_functions import plant_ode, rk4_step
from cabledamp.numerics.simulate import (
    CHUNK,
    equilibrium,
    preload_currents,
    simulate,
    simulate_sensitivities,
    staged,
)


def _inputs(params, n: int, fs: float = 1000.0):
    t = np.arange(n) / fs
    i0 = preload_currents(params)
    u = i0[None, :] + 0.3 * np.column_stack(
        [np.sin(2 * np.pi * 7 * t), np.sin(2 * np.pi * 13 * t + 1.0)]
    )
    d = np.column_stack(
        [1e-3 * np.sin(2 * np.pi * 3 * t), 6e-3 * np.pi * np.cos(2 * np.pi * 3 * t), 0.2 * t]
    )
    return t, u, d


@pytest.mark.parametrize("n", [2, CHUNK, CHUNK + 1, 2 * CHUNK + 345])
def test_chunks_give_the_bits_of_one_long_map(params, n) -> None:
    """Stepping in chunks of CHUNK (the steps after the last full one taken one at a time) is
    the one mapaccum over the record, bit for bit, with effects and two RK4 substeps."""
    params.update({"tau_c1": 0.02, "tau_c2": 0.01, "T_a1": 2e-3, "T_a2": 3e-3})
    model = build_model(params)
    t, u, d = _inputs(params, n)
    x0 = equilibrium(model, params, u[0], d[0])
    traj = simulate(params, t, u, d, x0=x0, model=model)
    pv = np.array(param_values(model, params))
    one = rk4_step(plant_ode(model), 2).mapaccum("sim", n - 1)
    out = one(x0, staged(u).T, staged(d).T, np.tile(pv[:, None], (1, n - 1)), t[1] - t[0])
    expected = np.vstack([x0[None, :], np.array(out).T])
    assert traj.states.shape == expected.shape
    assert np.array_equal(traj.states, expected)


def test_held_inputs_are_each_steps_first_sample(params) -> None:
    """``hold=True``: each sample held over the step it starts (FMI's input hold), bit for bit
    the map on the first samples; the default (the mean of a step's two samples) differs."""
    model = build_model(params)
    t, u, d = _inputs(params, 40)
    x0 = equilibrium(model, params, u[0], d[0])
    held = simulate(params, t, u, d, x0=x0, model=model, substeps=2, hold=True)
    pv = np.array(param_values(model, params))
    one = rk4_step(plant_ode(model), 2).mapaccum("sim", len(t) - 1)
    out = one(x0, u[:-1].T, d[:-1].T, np.tile(pv[:, None], (1, len(t) - 1)), t[1] - t[0])
    assert np.array_equal(held.states, np.vstack([x0[None, :], np.array(out).T]))
    mean = simulate(params, t, u, d, x0=x0, model=model, substeps=2)
    assert np.abs(mean.states - held.states).max() > 1e-9


def test_sensitivities_are_the_derivatives_of_the_discrete_map(params) -> None:
    """dx/dtheta for tied and single groups, two substeps, only the rows asked for: central
    differences of the same simulation agree, and the states are those of `simulate`."""
    params.update({"T_a1": 2e-3, "T_a2": 2e-3})
    model = build_model(params)
    t, u, d = _inputs(params, 1500)
    x0 = equilibrium(model, params, u[0], d[0])
    groups = (("k_L",), ("T_a1", "T_a2"), ("b_M2",))
    rows, sens_rows = (0, 1, 2), (0, 2)
    h = t[1] - t[0]
    states, sens = simulate_sensitivities(
        model, params, x0, u, d, h, groups, rows, sens_rows, substeps=2
    )
    assert states.shape == (len(t), 3) and sens.shape == (len(t), 2, 3)
    assert np.array_equal(states, simulate(params, t, u, d, x0=x0, model=model).states[:, :3])
    for j, keys in enumerate(groups):
        step = 1e-5 * params[keys[0]]
        up, dn = dict(params), dict(params)
        for k in keys:
            up[k] += step
            dn[k] -= step
        fd = (
            simulate_sensitivities(model, up, x0, u, d, h, rows=sens_rows, substeps=2)[0]
            - simulate_sensitivities(model, dn, x0, u, d, h, rows=sens_rows, substeps=2)[0]
        ) / (2 * step)
        scale = np.abs(fd).max(axis=0)
        assert np.all(scale > 0), keys
        assert np.all(np.abs(sens[:, :, j] - fd).max(axis=0) <= 1e-4 * scale), keys


def test_compiled_steps_agree_with_casadi_and_fall_back_without_a_compiler(
    tmp_path, monkeypatch
) -> None:
    """The compiled chunk of steps gives the virtual machine's states and sensitivities to
    rounding, is built once into the cache folder, and without a compiler the function is used
    as it is."""
    from cabledamp.numerics import compiled as native

    monkeypatch.setenv("CABLEDAMP_CACHE", str(tmp_path))
    model = with_effects(paper_model(), ["coulomb_friction"])
    params = load_params()
    params.update(tau_c1=0.01, tau_c2=0.02)
    n = 2500
    t = np.arange(n) * 1e-3
    u = preload_currents(params)[None, :] + 0.3 * np.column_stack(
        [np.sin(2 * np.pi * 7 * t), np.sin(9 * t)]
    )
    d = np.zeros((n, 3))
    x0 = equilibrium(model, params, u[0])
    groups = (("k_L",), ("tau_c1",), ("b_M1", "b_M2"))
    args = (model, params, x0, u, d, 1e-3, groups)
    ref = simulate_sensitivities(*args, sens_rows=(0, 1, 2))
    fast = simulate_sensitivities(*args, sens_rows=(0, 1, 2), native=True)
    for a, b in zip(ref, fast, strict=True):
        assert np.allclose(a, b, rtol=1e-10, atol=1e-14 * np.max(np.abs(a)))
    assert np.max(np.abs(ref[1])) > 0
    assert len(list(tmp_path.glob("*.so"))) == 1
    fn = casadi.Function("square", [x := casadi.SX.sym("x")], [x * x])
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    native._compiler.cache_clear()
    try:
        assert native.compiled(fn) is fn
    finally:
        native._compiler.cache_clear()


def test_a_parameter_file_with_measurement_terms_records_the_map_of_x_n(tmp_path) -> None:
    """simulate-experiment with a gain error, a quadratic, an offset and a delay of the tracker
    in the parameter file: the record's x_n is c0 + (1 + c1) x + c2 x^2 of the true tip position
    x delayed by tau_d (the map on the delayed x_n), the drive angles are the true ones."""
    from cabledamp.cli import main
    from cabledamp.core.records import read_record
    from cabledamp.derivation.parameters import to_toml
    from cabledamp.numerics.experiments import sweep_currents
    from cabledamp.numerics.signals import delayed

    params = load_params()
    terms = {
        "term_measurement__offset": 4e-4,
        "term_measurement__x_n": -0.07,
        "term_measurement__pow2_x_n": 45.0,
        "tau_d": 2.5e-3,
    }
    path = tmp_path / "tracker.toml"
    path.write_text(to_toml(params | terms))
    out = tmp_path / "rec.csv"
    args = ["simulate-experiment", "--params", str(path), "--experiment", "drive1"]
    assert main([*args, "--duration", "2", "--noise", "0", "--out", str(out)]) == 0
    rec = read_record(out).columns
    t = rec["t"]
    amplitude = 0.4 * abs(preload_currents(params)[0])
    u = sweep_currents(params, 1, t, 0.5, 30.0, amplitude, None, "logarithmic")
    traj = simulate(params, t, u)
    x = delayed(traj["x_n"], terms["tau_d"], 1000.0)
    expected = terms["term_measurement__offset"] + (1 - 0.07) * x + 45.0 * x**2
    scale = float(np.max(np.abs(x - x[0])))
    assert np.max(np.abs(rec["x_n"] - expected)) < 1e-6 * scale
    assert np.max(np.abs(rec["x_n"] - x)) > 0.05 * scale  # the map is not the identity here
    assert np.allclose(rec["phi1"], traj["phi1"], rtol=0, atol=1e-9)
    model = build_model(validate(tomllib.loads(path.read_text()), "tracker"))
    assert set(terms) - {"tau_d"} <= set(model.effects)
