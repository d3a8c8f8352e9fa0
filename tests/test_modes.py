"""Modal table and physics of the linear models beyond the paper."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from test_linearize import other_params

from cabledamp.derivation import statespace
from cabledamp.derivation.linearize import operating_point_values
from cabledamp.derivation.modes import modal_table, modes_of_eigenvalues
from cabledamp.derivation.parameters import load_params


@pytest.mark.parametrize("params", [dict(load_params()), other_params()])
def test_dc_gain_of_x_n_over_w_is_one_over_k_in_torque_mode(params):
    for ss in (statespace.torque_mode(), statespace.torque_mode_physical()):
        A, B, C, _ = ss.numeric(params)
        bw = B[:, [ss.input_index("w")]]
        assert float(-(C @ np.linalg.solve(A, bw))[0, 0]) == pytest.approx(1 / params["k"])


def test_position_mode_dc_gain_includes_cable_stiffness():
    params = other_params()
    op = operating_point_values(params)
    kc = sum(params["k_L"] * np.cos(op[f"alpha_{i}"]) ** 2 / op[f"L_{i}"] for i in (1, 2))
    A, B, C, _ = statespace.position_mode().numeric(params)
    dc = float(-(C @ np.linalg.solve(A, B[:, [3]]))[0, 0])
    assert dc == pytest.approx(1 / (params["k"] + kc))


@pytest.mark.parametrize("params", [dict(load_params()), other_params()])
def test_uncontrolled_models_have_all_poles_in_the_left_half_plane(params):
    for ss in (
        statespace.beam_alone(),
        statespace.position_mode(),
        statespace.torque_mode(),
        statespace.torque_mode_physical(),
        statespace.position_mode_physical(),
    ):
        A = ss.numeric(params)[0]
        assert np.linalg.eigvals(A).real.max() < 0


def test_paper_and_physical_realizations_share_eigenvalues():
    params = other_params()
    ev1 = np.sort_complex(np.linalg.eigvals(statespace.torque_mode().numeric(params)[0]))
    ev2 = np.sort_complex(np.linalg.eigvals(statespace.torque_mode_physical().numeric(params)[0]))
    assert np.allclose(ev1, ev2, rtol=1e-9)


def test_mode_convention():
    wn, zeta = 2 * np.pi * 7.0, 0.3
    ev = np.roots([1, 2 * zeta * wn, wn**2])
    (m,) = modes_of_eigenvalues(np.append(ev, -5.0))
    assert m["f_hz"] == pytest.approx(7.0) and m["zeta"] == pytest.approx(0.3)


def test_beam_mode_is_eq_10():
    params = dict(load_params())
    (m,) = modal_table(params)["beam"]
    wn = np.sqrt(params["k"] / params["m"])
    assert m["f_hz"] == pytest.approx(wn / (2 * np.pi))
    assert m["zeta"] == pytest.approx(params["b"] / (2 * np.sqrt(params["k"] * params["m"])))


def test_cli_modes_json(tmp_path):
    out = tmp_path / "m.json"
    proc = subprocess.run(
        [sys.executable, "-m", "cabledamp.cli", "modes", "--json", str(out)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    d = json.loads(out.read_text())
    for key, n in (("beam", 1), ("position_mode", 1), ("torque_mode", 3)):
        f = [m["f_hz"] for m in d[key]]
        assert len(f) == n and f == sorted(f)
