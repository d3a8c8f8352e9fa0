"""The derivative filter and the refit's sensitivities against finite differences (the
numbers diagnose builds on)."""

from __future__ import annotations

import numpy as np

from cabledamp.derivation.parameters import load_params
from cabledamp.diagnosis import outputs, record
from cabledamp.numerics.experiments import preload_currents, sweep_experiment
from cabledamp.numerics.record_prep import filtered_derivatives

# records of the independent stand simulator (`stands.independent_stand`:
# hand-written right-hand side, scipy solve_ivp, other effect forms, excitations and noise);
# seed 100 and up were never used for calibration.  The full confusion runs are in
# benchmarks/bench_independent.py.


def test_filtered_derivatives_keep_the_acceleration() -> None:
    """Derivatives under one filter: a 100 Hz sine's acceleration is H(f) (jw)^2, not H^2."""
    fs, cutoff = 1000.0, 60.0
    t = np.arange(4000) / fs
    for f in (5.0, 40.0, 100.0):
        y = np.sin(2 * np.pi * f * t)
        _, yd, ydd = filtered_derivatives(y, fs, cutoff)
        h = 1.0 / (1.0 + (f / cutoff) ** 8)
        w = 2 * np.pi * f
        mid = slice(500, 3500)
        assert np.allclose(ydd[mid], -h * w**2 * y[mid], atol=2e-3 * w**2)
        assert np.allclose(yd[mid], h * w * np.cos(w * t[mid]), atol=2e-3 * w)


def test_sensitivities_match_finite_differences() -> None:
    """The CasADi sensitivities of the simulated outputs agree with finite differences."""
    params = load_params()
    params.update({"k_L": 0.9 * params["k_L"], "tau_c1": 0.01, "tau_c2": 0.02})
    i_pre = preload_currents(params)
    cols = sweep_experiment(params, 2, duration=3.0, amplitude=0.5 * abs(i_pre[1]), seed=11)
    data = record.prepare(cols, n_blocks=4)
    groups = (("k_L",), ("I_2",), ("T_a1", "T_a2"))
    start = dict(params)
    start.update({"T_a1": 2e-3, "T_a2": 2e-3})
    effects = ("actuator_lag", "coulomb_friction")
    sim = outputs.simulate_outputs(effects, start, data, groups)
    for j, keys in enumerate(groups):
        h = 1e-5 * start[keys[0]]
        up, dn = dict(start), dict(start)
        for k in keys:
            up[k] += h
            dn[k] -= h
        fd = (
            outputs.simulate_outputs(effects, up, data).y
            - outputs.simulate_outputs(effects, dn, data).y
        ) / (2 * h)
        scale = np.abs(fd).max(axis=0)
        assert np.all(np.abs(sim.dy[:, :, j] - fd).max(axis=0) <= 2e-3 * scale + 1e-15), keys


def test_delay_sensitivity_and_modal_parameters() -> None:
    """tau_d and the modal form (m_2, f_2, zeta_2) of the second mode differentiate right."""
    params = load_params()
    params.update({"tau_d": 3e-3, "m_2": 0.15, "f_2": 60.0, "zeta_2": 0.03})
    i_pre = preload_currents(params)
    cols = sweep_experiment(load_params(), 1, duration=3.0, amplitude=abs(i_pre[0]), seed=5)
    data = record.prepare(cols, n_blocks=4)
    groups = (("tau_d",), ("m_2",), ("f_2",), ("zeta_2",), ("b_L",))
    effects = ("measurement_delay", "second_beam_mode")
    sim = outputs.simulate_outputs(effects, params, data, groups)
    for j, (key,) in enumerate(groups):
        h = 1e-4 * params[key]
        up, dn = dict(params), dict(params)
        up[key] += h
        dn[key] -= h
        fd = (
            outputs.simulate_outputs(effects, up, data).y
            - outputs.simulate_outputs(effects, dn, data).y
        ) / (2 * h)
        scale = np.abs(fd).max()
        assert np.abs(sim.dy[:, :, j] - fd).max() <= 1e-2 * scale, key


def test_measurement_map_sensitivities_match_finite_differences() -> None:
    """The recorded x_n through the output map (gain error, quadratic) of the delayed x_n:
    its sensitivities to the map's coefficients, to the delay and to a parameter of the
    dynamics (the map's slope times the state's) agree with finite differences."""
    params = load_params()
    params.update(
        {"tau_d": 3e-3, "term_measurement__x_n": 0.08, "term_measurement__pow2_x_n": -60.0}
    )
    i_pre = preload_currents(params)
    cols = sweep_experiment(load_params(), 1, duration=3.0, amplitude=abs(i_pre[0]), seed=7)
    data = record.prepare(cols, n_blocks=4)
    groups = (
        ("term_measurement__x_n",),
        ("term_measurement__pow2_x_n",),
        ("tau_d",),
        ("k_L",),
    )
    effects = ("measurement_delay", "term_measurement__pow2_x_n", "term_measurement__x_n")
    sim = outputs.simulate_outputs(effects, params, data, groups)
    plain = outputs.simulate_outputs(("measurement_delay",), params, data)
    assert np.max(np.abs(sim.y[:, 0] - plain.y[:, 0])) > 0.05 * np.max(np.abs(plain.y[:, 0]))
    for j, (key,) in enumerate(groups):
        h = 1e-4 * abs(params[key])
        up, dn = dict(params), dict(params)
        up[key] += h
        dn[key] -= h
        fd = (
            outputs.simulate_outputs(effects, up, data).y
            - outputs.simulate_outputs(effects, dn, data).y
        ) / (2 * h)
        scale = np.abs(fd).max()
        assert scale > 0 and np.abs(sim.dy[:, :, j] - fd).max() <= 1e-2 * scale, key
