"""The model value, its CasADi translation, the simulator, parameter and record input."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from cabledamp.core.errors import InputError
from cabledamp.core.params import vector
from cabledamp.core.records import read_record, write_record
from cabledamp.derivation import symbols as s
from cabledamp.derivation.effects import EFFECT_NAMES, build_model, param_values, with_effects
from cabledamp.derivation.model import paper_model
from cabledamp.derivation.parameters import load_params
from cabledamp.numerics.casadi_functions import linearization, plant_ode, quantities
from cabledamp.numerics.simulate import equilibrium, simulate


def test_jacobian_matches_finite_differences(params):
    model = build_model(params)
    f = plant_ode(model)
    lin = linearization(model)
    rng = np.random.default_rng(1)
    x0 = rng.normal(scale=[1e-3, 1e-2, 1e-2, 1e-2, 0.1, 0.1])
    u0, d0 = np.array([1.0, -1.0]), np.array([1e-4, 0.0, 0.5])
    A = np.array(lin(x0, u0, d0, vector(params))[0])
    h = 1e-7
    fd = np.column_stack(
        [
            (
                np.array(f(x0 + h * e, u0, d0, vector(params)))
                - np.array(f(x0 - h * e, u0, d0, vector(params)))
            ).ravel()
            / (2 * h)
            for e in np.eye(6)
        ]
    )
    assert np.allclose(A, fd, rtol=1e-5, atol=1e-6 * np.abs(A).max())


def test_uncontrolled_model_is_passive_and_stable(params):
    model = build_model(params)
    A = np.array(linearization(model)(np.zeros(6), [0, 0], [0, 0, 0], vector(params))[0])
    assert np.all(np.linalg.eigvals(A).real < 0)
    # free motion from a tip deflection, no current: the stored energy (kinetic, beam spring and
    # the cables' strain energy k_L xi_i^2 / (2 L_i) of Eq. (2)) falls at every step
    t = np.arange(0, 1.0, 1e-3)
    x0 = np.array([2e-3, 0, 0, 0, 0, 0])
    traj = simulate(params, t, np.zeros((len(t), 2)), x0=x0, model=model)
    n = len(t)
    q = quantities(model, [s.xi1, s.xi2, s.L1, s.L2], "cables").map(n)
    pv = np.tile(np.array(param_values(model, params))[:, None], n)
    xi1, xi2, L1, L2 = np.array(q(traj.states.T, np.zeros((2, n)), np.zeros((3, n)), pv))
    kinetic = 0.5 * (
        params["m"] * traj["xd_n"] ** 2
        + params["I_1"] * traj["phid1"] ** 2
        + params["I_2"] * traj["phid2"] ** 2
    )
    beam = 0.5 * params["k"] * traj["x_n"] ** 2
    cables = 0.5 * params["k_L"] * (xi1**2 / L1 + xi2**2 / L2)
    energy = kinetic + beam + cables
    assert np.diff(energy).max() <= 1e-9 * energy[0]
    assert energy[-1] < 1e-3 * energy[0]
    # the cables store a large share, and without them the balance would not hold
    assert cables.max() > 0.5 * energy.max()
    assert np.diff(kinetic + beam).max() > 1e-2 * energy[0]


def test_dc_gain_is_one_over_k_in_torque_mode(params):
    model = build_model(params)
    _, _, E = linearization(model)(np.zeros(6), [0, 0], [0, 0, 0], vector(params))
    A = np.array(linearization(model)(np.zeros(6), [0, 0], [0, 0, 0], vector(params))[0])
    Bw = np.array(E)[:, 2]
    dc = -np.linalg.solve(A, Bw)[0]
    assert dc == pytest.approx(1.0 / params["k"], rel=1e-9)


def test_every_effect_extends_the_model_without_changing_the_base(params):
    base = paper_model()
    full = with_effects(base, EFFECT_NAMES)
    assert full.states[:6] == base.states
    assert full.params[:19] == base.params
    assert len(full.states) == 10
    assert base.effects == ()


def test_equilibrium_with_preload_has_taut_cables(params):
    model = build_model(params)
    pv = param_values(model, params)
    x0 = equilibrium(model, params, np.array([1.0, -1.0]))
    f = np.array(plant_ode(model)(x0, [1.0, -1.0], [0, 0, 0], pv))
    assert np.abs(f).max() < 1e-8
    # both cables carry the preload at rest: F_i r_i = k_ti |i_i| on each rotor (Eq. (1))
    forces = np.array(quantities(model, [s.F1, s.F2], "F")(x0, [1.0, -1.0], [0, 0, 0], pv)).ravel()
    expected = [params["k_t1"] / params["r_1"], params["k_t2"] / params["r_2"]]
    assert np.allclose(forces, expected, rtol=1e-9)


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("m = -1.0", "m"),
        ("foo = 1.0", "foo"),
        ("b = -0.1", "b"),
        ("m = 'heavy'", "m"),
    ],
)
def test_bad_parameter_files_name_the_field(tmp_path, text, field):
    good = load_params()
    lines = [f"{k} = {v!r}" for k, v in good.items() if k != field]
    path = tmp_path / "p.toml"
    path.write_text("\n".join(lines + [text]) + "\n")
    with pytest.raises(InputError) as err:
        load_params(path)
    assert err.value.field == field


def test_unreachable_geometry_is_refused(tmp_path):
    good = load_params()
    good.update({"dx_1": 0.01, "y_1": good["y_n"], "r_1": 0.5})
    path = tmp_path / "p.toml"
    path.write_text("\n".join(f"{k} = {v!r}" for k, v in good.items()) + "\n")
    with pytest.raises(InputError, match="radicand"):
        load_params(path)


def test_record_validation(tmp_path):
    t = np.arange(0, 1, 1e-3)
    cols = {n: np.zeros_like(t) for n in ("i1", "i2", "phi1", "phi2", "x", "x_n")}
    write_record(tmp_path / "ok.csv", {"t": t, **cols})
    assert len(read_record(tmp_path / "ok.csv")) == len(t)
    bad = dict(cols)
    bad["x_n"] = cols["x_n"].copy()
    bad["x_n"][10] = np.nan
    write_record(tmp_path / "nan.csv", {"t": t, **bad})
    with pytest.raises(InputError, match="NaN"):
        read_record(tmp_path / "nan.csv")
    t2 = t.copy()
    t2[50:] += 0.01
    write_record(tmp_path / "jump.csv", {"t": t2, **cols})
    with pytest.raises(InputError, match="uniform"):
        read_record(tmp_path / "jump.csv")
    del cols["phi2"]
    write_record(tmp_path / "miss.csv", {"t": t, **cols})
    with pytest.raises(InputError) as err:
        read_record(tmp_path / "miss.csv")
    assert err.value.field == "phi2"


def test_cli_bad_input_exits_2_with_one_line(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("m = [1, 2\n")
    proc = subprocess.run(
        [sys.executable, "-m", "cabledamp.cli", "params", "--params", str(path)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1
    assert str(path) in proc.stderr


def test_an_effect_with_a_missing_key_names_the_file_and_the_key(tmp_path):
    good = load_params()
    path = tmp_path / "lag.toml"
    lines = [f"{k} = {v!r}" for k, v in good.items()] + ["T_a1 = 0.002"]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as err:
        load_params(path)
    assert err.value.field == "T_a2"
    assert str(path) in str(err.value)


def test_an_input_error_survives_a_worker_process():
    """Raised in a worker of the diagnosis, the error reaches the command whole (pickled)."""
    import pickle

    err = pickle.loads(pickle.dumps(InputError("rec.csv", "w", "the record needs a force")))
    assert isinstance(err, InputError)
    assert (err.source, err.field, err.message) == ("rec.csv", "w", "the record needs a force")
    assert str(err) == "rec.csv: field 'w': the record needs a force"
