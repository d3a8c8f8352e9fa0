"""``diagnose --controller DIR`` and ``simulate-experiment --experiment shaker`` (Sec. 4).

The closed-loop comparison must reproduce a clean record of its own loop, its noise model must
score a right model near 1 on a noisy one, and bad input gets one line and exit status 2.  The
diagnoses of records with hidden effects are in tests/test_diagnose_loop_effects.py (slow).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cabledamp.cli import main
from cabledamp.control.embedded import design_embedded_controller
from cabledamp.control.shaker import ShakerTest, shaker_experiment
from cabledamp.core.records import read_record, write_record
from cabledamp.derivation.parameters import load_params
from cabledamp.diagnosis.loop_fit import LoopSimulator, noise_model, score
from cabledamp.diagnosis.loop_record import CHANNELS, prepare_loop_record

ROOT = Path(__file__).resolve().parents[1]
SHORT = ShakerTest(duration=12.0)


@pytest.fixture(scope="module")
def design():
    p = dict(load_params(ROOT / "generated" / "parameters.toml"))
    return p, design_embedded_controller(p)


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
    # the tracker's white noise is found (5 um RMS at noise = 1)
    assert 4e-6 < noise.sensor_rms[0] < 6e-6


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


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
