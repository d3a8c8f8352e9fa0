"""``diagnose --controller DIR`` and ``simulate-experiment --experiment shaker`` (Sec. 4).

The closed-loop comparison must reproduce a clean record of its own loop, its noise model must
score a right model near 1 on a noisy one, and bad input gets one line and exit status 2.  The
diagnoses of records with hidden effects are in tests/test_diagnose_loop_effects.py (slow).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cabledamp.cli import main
from cabledamp.control.embedded import design_embedded_controller
from cabledamp.control.shaker import ShakerTest, shaker_experiment
from cabledamp.core.records import read_record, write_record
from cabledamp.core.sensors import Sensors
from cabledamp.derivation.parameters import load_params
from cabledamp.diagnosis.loop_fit import LoopFit, LoopSimulator, NoiseModel, noise_model, score
from cabledamp.diagnosis.loop_record import CHANNELS, prepare_loop_record
from cabledamp.diagnosis.loop_workflow import comparable_score

ROOT = Path(__file__).resolve().parents[1]
SHORT = ShakerTest(duration=12.0)


@pytest.fixture(scope="module")
def design():
    p = dict(load_params(ROOT / "generated" / "parameters.toml"))
    return p, design_embedded_controller(p)


@pytest.mark.slow
def test_shaker_record_from_the_command(tmp_path, capsys):
    out = tmp_path / "shaker.csv"
    args = ["simulate-experiment", "--experiment", "shaker", "--out", str(out)]
    assert main([*args, "--duration", "6", "--controller", str(ROOT / "generated")]) == 0
    rec = read_record(out)
    cols = rec.columns
    assert list(cols)[:8] == ["t", "i1", "i2", "phi1", "phi2", "x", "x_n", "w"]
    assert np.isclose(cols["t"][1] - cols["t"][0], 1e-3)
    # the controller keeps cable 1 above its floor and cable 2 below its ceiling (i2 < 0)
    assert cols["i1"].min() > 0.2 and cols["i2"].max() < -0.1
    assert 1.0 < np.max(np.abs(cols["w"])) < 1.6
    assert np.all(np.abs(cols["w"][cols["t"] < 0.99]) < 0.05)  # the lead-in at rest
    again = tmp_path / "again.csv"
    assert main([*args[:-1], str(again), "--duration", "6"]) == 0
    assert np.array_equal(read_record(again).columns["i1"], cols["i1"])


def test_the_loop_reproduces_a_clean_record(design):
    p, ctrl = design
    lag = {**p, "T_a1": 1.9e-3, "T_a2": 1.9e-3}
    cols = shaker_experiment(lag, ctrl, SHORT, noise=0.0)
    rec = prepare_loop_record(cols, ctrl.Ts, "clean")
    sim = LoopSimulator(ctrl, rec)
    right = sim.outputs(lag)
    rel = np.sqrt(np.mean((right - rec.measured)[rec.test] ** 2, 0)) / rec.scale()
    assert np.all(rel < 1e-3), dict(zip(CHANNELS, rel, strict=True))
    wrong = sim.outputs(p)  # without the lag: the currents differ clearly
    rel_wrong = np.sqrt(np.mean((wrong - rec.measured)[rec.test] ** 2, 0)) / rec.scale()
    assert rel_wrong[3] > 50 * rel[3]


def test_the_noise_model_scores_a_right_model_near_one(design):
    p, ctrl = design
    cols = shaker_experiment(p, ctrl, SHORT, noise=1.0, seed=3)
    rec = prepare_loop_record(cols, ctrl.Ts, "noisy")
    sim = LoopSimulator(ctrl, rec)
    clean = sim.outputs(p)
    noise = noise_model(sim, p, clean)
    fit = score(rec, noise, clean, (), p)
    for name, value in fit.channel_scores.items():
        assert 0.5 < value < 1.6, (name, fit.channel_scores)
    # the tracker's white noise is found (its noise and its steps' q^2/12 at noise = 1)
    tracker = Sensors.of(p).error_sigma[0]
    assert 0.8 * tracker < noise.sensor_rms[0] < 1.2 * tracker


def test_a_lagged_loop_has_its_own_noise_model(design):
    """A current-loop lag feeds the sensor noise through the loop differently: the right
    model scores near 1 only in its own noise model, and compares better than the model
    without the lag once both are scored in their own."""
    p, ctrl = design
    lag = {**p, "T_a1": 2.5e-3, "T_a2": 2.5e-3}
    cols = shaker_experiment(lag, ctrl, SHORT, noise=1.0, seed=5)
    rec = prepare_loop_record(cols, ctrl.Ts, "lagged")
    sim = LoopSimulator(ctrl, rec)
    fits = {}
    for name, q in (("lag", lag), ("no lag", p)):
        clean = sim.outputs(q)
        noise = noise_model(sim, q, clean)
        fits[name] = (score(rec, noise, clean, (), q), noise)
    right, own = fits["lag"]
    wrong, current = fits["no lag"]
    for name, value in right.channel_scores.items():
        assert 0.5 < value < 1.6, (name, right.channel_scores)
    assert np.all(own.residual_rms[3:] > current.residual_rms[3:])  # the currents' noise grows
    assert score(rec, current, sim.outputs(lag), (), lag).score > 2.0  # not in the other's
    assert comparable_score(right, own, current) < 0.5 * wrong.score


def _fit_with(channel_scores: np.ndarray) -> LoopFit:
    per = dict(zip(CHANNELS, map(float, channel_scores), strict=True))
    return LoopFit((), {}, (), np.zeros((1, 5)), float(np.mean(channel_scores)), per, per)


def _noise(residual_rms: np.ndarray) -> NoiseModel:
    return NoiseModel(residual_rms, residual_rms, residual_rms)


channel_values = st.lists(st.floats(0.05, 1.0), min_size=5, max_size=5).map(np.array)
inflations = st.lists(st.floats(1.0, 30.0), min_size=5, max_size=5).map(np.array)


@given(channel_values, inflations)
def test_a_model_that_only_inflates_its_noise_gains_nothing(at_floor, factor):
    """Residuals at or below the noise floor, the same residuals over a larger own noise:
    the comparable score never falls below the current model's."""
    current = _noise(np.full(5, 2e-6))
    own = _noise(current.residual_rms * factor)
    candidate = _fit_with(at_floor / factor**2)
    assert comparable_score(candidate, own, current) >= float(np.mean(at_floor)) - 1e-12


@given(st.lists(st.floats(0.05, 100.0), min_size=5, max_size=5).map(np.array), inflations)
def test_inflating_the_noise_leaves_at_least_one_plus_the_log_of_the_residual(scores, factor):
    """However its noise grows, a model whose residuals score S_j in the current noise keeps
    at least the mean of 1 + ln S_j (the residual it does not explain still counts)."""
    current = _noise(np.full(5, 1e-3))
    own = _noise(current.residual_rms * factor)
    value = comparable_score(_fit_with(scores / factor**2), own, current)
    assert value >= float(np.mean(1.0 + np.log(scores))) - 1e-9


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


@pytest.mark.slow
def test_bad_controller_folders_and_records(tmp_path, capsys, design):
    p, ctrl = design
    cols = shaker_experiment(p, ctrl, ShakerTest(duration=9.0), noise=1.0)
    good = tmp_path / "rec.csv"
    write_record(good, cols)
    base = ["diagnose", "--data", str(good), "--controller"]
    assert main([*base, str(tmp_path / "nowhere")]) == 2
    assert "not a folder" in _one_line(capsys)
    half = tmp_path / "half"
    half.mkdir()
    (half / "parameters.toml").write_text((ROOT / "generated" / "parameters.toml").read_text())
    assert main([*base, str(half)]) == 2
    assert "MANIFEST" in _one_line(capsys)
    no_w = tmp_path / "no_w.csv"
    write_record(no_w, {k: v for k, v in cols.items() if k != "w"})
    assert main(["diagnose", "--data", str(no_w), "--controller", str(ROOT / "generated")]) == 2
    assert "'w'" in _one_line(capsys)
    slow = tmp_path / "slow.csv"
    write_record(slow, {k: v[::2] for k, v in cols.items()})
    assert main(["diagnose", "--data", str(slow), "--controller", str(ROOT / "generated")]) == 2
    assert "Ts = 1 ms" in _one_line(capsys)
    short = tmp_path / "short.csv"
    write_record(short, {k: v[:5000] for k, v in cols.items()})
    assert main(["diagnose", "--data", str(short), "--controller", str(ROOT / "generated")]) == 2
    assert "too short" in _one_line(capsys)
