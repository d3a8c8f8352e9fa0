"""The record simulator: the paper's experiments on the nonlinear model, with imperfections."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from cabledamp.cli import main
from cabledamp.core.params import Params
from cabledamp.core.records import RECORD_COLUMNS, Record, read_record
from cabledamp.core.sensors import Sensors
from cabledamp.identification import cable_drive
from cabledamp.numerics.experiments import (
    decay_experiment,
    preload_currents,
    sample_grid,
    sweep_experiment,
    taut_amplitude,
)


def _other_stand(params: Params) -> Params:
    """A stand that is not the paper's: other cable, drives and geometry."""
    p = dict(params)
    p.update(
        k_L=0.8 * p["k_L"],
        b_L=1.2 * p["b_L"],
        I_1=1.25 * p["I_1"],
        k_t2=0.8 * p["k_t2"],
        dx_1=0.8,
        dx_2=1.3,
        y_1=0.1,
        r_2=0.03,
    )
    return p


def test_preload_currents_follow_the_sign_convention(params):
    i1, i2 = preload_currents(params, 10.0)
    assert i1 > 0 > i2
    assert i1 * params["k_t1"] / params["r_1"] == pytest.approx(10.0)
    assert -i2 * params["k_t2"] / params["r_2"] == pytest.approx(10.0)


@pytest.mark.parametrize("drive", [1, 2])
def test_clean_sweep_obeys_eqs_14_and_19_and_keeps_both_cables_taut(params, drive):
    """A noise-free record satisfies the balances (14), (19) with the stand's own parameters."""
    p = _other_stand(params)
    rec = sweep_experiment(p, drive, duration=12.0, f0=0.5, f1=30.0, noise=0.0)
    assert tuple(rec) == RECORD_COLUMNS
    other = rec[f"i{3 - drive}"]
    assert np.ptp(other) == 0.0  # constant preload on the other drive
    assert np.ptp(rec[f"i{drive}"]) > 0.2 * abs(other[0]) * p[f"k_t{3 - drive}"] / p[f"k_t{drive}"]
    prep = cable_drive.prepare(Record("clean", rec), p)
    keep = prep.keep

    def rel_residual(U: np.ndarray, V: np.ndarray, theta: list[float]) -> float:
        res = (U - V @ np.array(theta))[keep]
        return float(np.sqrt(np.mean(res**2) / np.mean(U[keep] ** 2)))

    U, V = cable_drive.cable_columns(prep, p)
    assert rel_residual(U, V, [p["k_L"], p["b_L"]]) < 1e-3
    assert rel_residual(U, V, [1.2 * p["k_L"], p["b_L"]]) > 0.1  # the check can fail
    Ud, Vd = cable_drive.drive_columns(prep, p, p["k_L"], p["b_L"], drive)
    assert rel_residual(Ud, Vd, [p[f"k_t{drive}"], p[f"I_{drive}"], p[f"b_M{drive}"]]) < 5e-3
    g = prep.sig
    for j in (1, 2):  # Eq. (2) along the record: both cables taut all along
        tension = (p["k_L"] * g[f"xi_{j}"] + p["b_L"] * g[f"xid_{j}"]) / g[f"L_{j}"]
        assert tension[keep].min() > 0.2 * 20.0


def test_taut_amplitude_shrinks_for_a_weak_preload(params):
    t = sample_grid(6.0, 1000.0)
    strong = taut_amplitude(params, 1, t, preload=20.0)
    weak = taut_amplitude(params, 1, t, preload=2.0)
    assert weak < 0.2 * strong


def test_noise_model_quantizes_phi_and_drift_stays_below_0p3_hz(params):
    clean = sweep_experiment(params, 1, duration=20.0, noise=0.0, seed=4)
    noisy = sweep_experiment(params, 1, duration=20.0, noise=1.0, seed=4)
    sensors = Sensors.of(params)
    q = sensors.phi_steps[0]
    assert np.allclose(noisy["phi1"] / q, np.round(noisy["phi1"] / q), atol=1e-6)
    assert np.max(np.abs(noisy["phi1"] - clean["phi1"])) <= 0.5 * q + 6 * sensors.sigma_phi
    err = noisy["x"] - clean["x"]  # the cart is at rest: all of x is noise and drift
    spec = np.abs(np.fft.rfft(err * np.blackman(len(err)))) ** 2
    f = np.fft.rfftfreq(len(err), 1e-3)
    white = np.median(spec[f > 1.0])
    assert np.all(spec[(f > 0.5) & (f < 400)] < 30 * white)  # nothing but noise above 0.3 Hz
    assert spec[f < 0.3].max() > 1e3 * white  # the drift is there
    other = sweep_experiment(params, 1, duration=20.0, noise=1.0, seed=5)
    assert not np.allclose(other["x_n"], noisy["x_n"])


def test_effects_switch_on_by_their_keys(params):
    base = sweep_experiment(params, 2, duration=4.0, noise=0.0)
    delayed = sweep_experiment({**params, "tau_d": 0.01}, 2, duration=4.0, noise=0.0)
    shift = 10  # 10 ms at 1 kHz
    assert np.allclose(delayed["x_n"][shift:], base["x_n"][:-shift], atol=1e-9)
    assert np.allclose(delayed["phi2"], base["phi2"])
    friction = sweep_experiment({**params, "tau_c1": 0.02, "tau_c2": 0.02}, 2, 4.0, noise=0.0)
    assert np.max(np.abs(friction["phi2"] - base["phi2"])) > 1e-3


def test_decay_has_the_beam_frequency_damping_and_offset(params):
    p = {**params, "k": 1.2 * params["k"], "b": 2.0 * params["b"]}
    rec = decay_experiment(p, duration=10.0, noise=0.0, offset=0.05)
    wn = np.sqrt(p["k"] / p["m"])
    zeta = p["b"] / (2 * np.sqrt(p["k"] * p["m"]))
    a = rec["a"] - 0.05
    t = rec["t"]
    model = a[0] * np.exp(-zeta * wn * t) * np.cos(wn * np.sqrt(1 - zeta**2) * t)
    # an acceleration from rest has a small phase term; the envelope and frequency must agree
    assert np.max(np.abs(a - model)) < 0.02 * abs(a[0])


@pytest.mark.slow
def test_cli_writes_a_contract_record(tmp_path):
    out = tmp_path / "d2.csv"
    js = tmp_path / "d2.json"
    cmd = [sys.executable, "-m", "cabledamp.cli", "simulate-experiment", "--experiment"]
    args = ["simulate-experiment", "--experiment", "drive2", "--out", str(out)]
    assert main(args + ["--duration", "3", "--json", str(js)]) == 0
    rec = read_record(out)
    assert len(rec) == 3000 and rec.fs == pytest.approx(1000.0)
    info = json.loads(js.read_text())
    assert info["drive"] == 2 and info["amplitude"] > 0
    bad = subprocess.run(
        cmd + ["decay", "--out", str(tmp_path / "x.csv"), "--noise", "-1"],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.csv").exists()
