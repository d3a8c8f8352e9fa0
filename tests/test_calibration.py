"""Geometry calibration: the bundled geometry reproduces the paper's modes; other targets work."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from cabledamp.core.errors import InputError
from cabledamp.derivation.modes import modal_table
from cabledamp.derivation.parameters import load_params, validate
from cabledamp.identification.calibration import (
    PAPER_TARGETS,
    ZETA_TOL,
    calibrate,
    geometry_from_invariants,
    invariants,
)


def test_bundled_geometry_reproduces_the_stated_modes():
    table = modal_table(dict(load_params()))
    for conf, targets in PAPER_TARGETS.items():
        got = table[conf]
        assert len(got) == len(targets)
        for m, (f, z) in zip(got, sorted(targets), strict=True):
            assert abs(m["f_hz"] - f) < 1e-3  # stated to 0.01 Hz
            assert abs(m["zeta"] - z) < ZETA_TOL  # stated to one digit


def test_calibration_on_other_targets_recovers_them():
    truth = dict(load_params())
    truth.update(r_1=0.015, r_2=0.025, dx_1=0.6, y_1=0.3, dx_2=0.35, y_2=0.1, k_L=14000.0)
    truth = validate(truth, "test")
    table = modal_table(truth)
    targets = {
        c: [(m["f_hz"], m["zeta"]) for m in table[c]] for c in ("position_mode", "torque_mode")
    }
    start = dict(load_params())
    start.update(r_1=0.015, r_2=0.025, k_L=14000.0)
    cal = calibrate(validate(start, "test"), targets, starts=8)
    for r in cal.residuals:
        assert abs(r["df_hz"]) < 1e-4 and abs(r["dzeta"]) < 1e-4
    # the written geometry reproduces the modes through the full path (Eq. (4) -> (35))
    new = dict(start)
    new.update(cal.geometry)
    table2 = modal_table(validate(new, "test"))
    for c in targets:
        assert np.allclose([m["f_hz"] for m in table2[c]], [f for f, _ in targets[c]], rtol=1e-5)
    inv_true = invariants(truth)
    assert all(cal.invariants[k] == pytest.approx(inv_true[k], rel=1e-3) for k in inv_true)


def test_position_mode_only_is_underdetermined_but_fits():
    cal = calibrate(dict(load_params()), {"position_mode": [(18.0, 0.35)]}, starts=4)
    assert cal.determined < 4
    (r,) = cal.residuals
    assert abs(r["df_hz"]) < 1e-3


def test_geometry_inversion_roundtrip():
    p = dict(load_params())
    p.update(r=0.01, r_1=0.03, r_2=0.02)
    geo = geometry_from_invariants(p, invariants(p))
    for k in ("dx_1", "y_1", "dx_2", "y_2"):
        assert geo[k] == pytest.approx(p[k], rel=1e-9)


def test_bad_targets_are_refused(tmp_path):
    with pytest.raises(InputError):
        calibrate(dict(load_params()), {"torque_mode": [(6.0, 1.5)]})
    bad = tmp_path / "t.toml"
    bad.write_text("[torque_mode]\nmodes = [{f_hz = 'x'}]\n")
    proc = subprocess.run(
        [sys.executable, "-m", "cabledamp.cli", "calibrate-geometry", "--targets", str(bad)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1


def test_cli_out_writes_a_complete_parameter_file(tmp_path):
    out = tmp_path / "p.toml"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "cabledamp.cli",
            "calibrate-geometry",
            "--position",
            "21.27:0.4",
            "--torque",
            "6.87:0.2",
            "--torque",
            "15.78:0.5",
            "--torque",
            "24.95:0.6",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    p = load_params(out)
    assert p["dx_1"] == pytest.approx(load_params()["dx_1"], rel=1e-3)
