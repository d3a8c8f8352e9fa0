"""Records read through the stand's sensors (`cabledamp.core.sensors`, the parameter keys
enc_counts_1, enc_counts_2, sigma_phi, sigma_xn, xn_resolution): the sweep records of
``simulate-experiment``, the closed-loop shaker record (Sec. 4) and the independent stands."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cabledamp.cli import main
from cabledamp.core.params import Params
from cabledamp.core.records import read_record
from cabledamp.core.sensors import Sensors
from cabledamp.numerics.experiments import sweep_experiment
from stands import independent_stand as stand

ROOT = Path(__file__).resolve().parents[1]


def _steps_off(signal: np.ndarray, step: float) -> float:
    """Largest distance of the samples from a multiple of ``step``, relative to the sample."""
    nearest = np.round(signal / step) * step
    return float(np.max(np.abs(signal - nearest) / np.maximum(np.abs(signal), step)))


def _held(signal: np.ndarray, step: float) -> float:
    """Share of the samples off a multiple of ``step`` by more than 1 % of it (0: quantized)."""
    frac = np.abs(signal / step - np.round(signal / step))
    return float(np.mean(frac > 0.01))


def test_sweep_record_reads_through_the_sensor_keys(params: Params) -> None:
    """Encoders of their own counts each (drive 2 at 2^14), the tracker in its steps, also at
    a smaller noise scale; the noise-free record is continuous."""
    p = {**params, "enc_counts_2": 2.0**14, "xn_resolution": 5e-6}
    sensors = Sensors.of(p)
    assert sensors.phi_steps == (2 * math.pi / 65536, 2 * math.pi / 2**14)
    for noise in (1.0, 0.3):
        rec = sweep_experiment(p, 1, duration=2.0, noise=noise, seed=1)
        assert _steps_off(rec["phi1"], 2 * math.pi / 65536) < 1e-12
        assert _steps_off(rec["phi2"], 2 * math.pi / 2**14) < 1e-12
        assert _steps_off(rec["x_n"], 5e-6) < 1e-12
        assert _steps_off(rec["x"], 5e-6) < 1e-12
    clean = sweep_experiment(p, 1, duration=2.0, noise=0.0)
    assert _held(clean["phi1"], sensors.phi_steps[0]) > 0.9
    assert _held(clean["x_n"], 5e-6) > 0.9
    # noise besides the steps: encoder noise moves readings by steps the clean angle holds
    noisy = sweep_experiment({**p, "sigma_phi": 1e-3}, 1, duration=2.0, noise=1.0, seed=1)
    assert np.std(noisy["phi1"] - clean["phi1"]) == pytest.approx(1e-3, rel=0.1)


def test_set_enc_counts_zero_gives_continuous_readings(tmp_path: Path) -> None:
    out = tmp_path / "d1.csv"
    args = ["simulate-experiment", "--experiment", "drive1", "--out", str(out)]
    assert main([*args, "--duration", "1", "--set", "enc_counts_1=0"]) == 0
    cols = read_record(out).columns
    q = 2 * math.pi / 65536
    assert _held(cols["phi1"], q) > 0.9  # drive 1 continuous
    assert _held(cols["phi2"], q) == 0.0  # drive 2 at the default 2^16 counts (CSV: 10 digits)


def test_shaker_record_holds_the_quantized_readings(params: Params) -> None:
    """The closed-loop record's encoders and tracker in their sensors' steps, the encoders'
    readings held over samples at rest (the controller saw the same)."""
    from cabledamp.control.shaker import ShakerTest, shaker_experiment
    from cabledamp.reports.controller_folder import load_controller_folder

    ctrl = load_controller_folder(ROOT / "generated").ctrl
    p = {**params, "enc_counts_1": 2.0**18}
    rec = shaker_experiment(p, ctrl, ShakerTest(duration=3.5), noise=1.0, seed=2)
    q1, q2 = Sensors.of(p).phi_steps
    assert _steps_off(rec["phi1"], q1) < 1e-12
    assert _steps_off(rec["phi2"], q2) < 1e-12
    assert _steps_off(rec["x_n"], 1e-6) < 1e-12 and _steps_off(rec["x"], 1e-6) < 1e-12
    rest = rec["t"] < 0.9
    assert np.count_nonzero(np.diff(rec["phi2"][rest])) < 0.5 * np.count_nonzero(rest)
    clean = shaker_experiment(p, ctrl, ShakerTest(duration=3.5), noise=0.0)
    assert _held(clean["phi1"][~rest], q1) > 0.9


def test_independent_stand_reads_through_its_sensors() -> None:
    """Default: the parameter defaults' sensors; given sensors; encoders drawn from bits."""
    rec = stand.make_record((), np.random.default_rng(4), duration=1.0)
    assert _steps_off(rec.columns["phi1"], 2 * math.pi / 65536) < 1e-12
    assert _steps_off(rec.columns["x_n"], 1e-6) < 1e-12
    assert "16-bit encoders, tracker 1 um steps" in rec.description
    coarse = Sensors((2.0**14, 2.0**20), 0.0, 2e-6, 0.0)
    rec2 = stand.make_record((), np.random.default_rng(4), duration=1.0, sensors=coarse)
    assert _steps_off(rec2.columns["phi1"], 2 * math.pi / 2**14) < 1e-12
    assert _steps_off(rec2.columns["phi2"], 2 * math.pi / 2**20) < 1e-12
    assert _held(rec2.columns["x_n"], 1e-6) > 0.9
    assert np.array_equal(rec.columns["i1"], rec2.columns["i1"])  # same stand, same noise
    drawn = stand.make_record((), np.random.default_rng(4), duration=1.0, bits=(13,))
    assert _steps_off(drawn.columns["phi2"], 2 * math.pi / 2**13) < 1e-12
    assert "13-bit encoders" in drawn.description


def test_independent_loop_reads_through_given_sensors() -> None:
    """The closed-loop stand: encoders of 17-20 bits and a continuous tracker by default, the
    readings of given sensors instead (the generated C sees the same)."""
    from stands import independent_loop as il

    if il.find_compiler() is None:
        pytest.skip("no C compiler (cc, gcc or clang; or $CC) to build generated/ with")
    ctrl = il.CController(il.GENERATED)
    own = il.make_loop_record((), np.random.default_rng(3), ctrl, duration=2.0)
    assert "tracker continuous" in own.description
    assert _held(own.columns["x_n"], 1e-6) > 0.9
    sensors = Sensors((2.0**18, 2.0**18), 1e-5, 2e-6, 1e-6)
    rec = il.make_loop_record((), np.random.default_rng(3), ctrl, duration=2.0, sensors=sensors)
    assert "18-bit encoders, tracker 1 um steps" in rec.description
    for name, step in (("phi1", sensors.phi_steps[0]), ("phi2", sensors.phi_steps[1])):
        assert _steps_off(rec.columns[name], step) < 1e-12
    assert _steps_off(rec.columns["x_n"], 1e-6) < 1e-12
    assert _steps_off(rec.columns["x"], 1e-6) < 1e-12
