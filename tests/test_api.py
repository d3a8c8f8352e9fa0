"""The Python interface, the linear models (export-linear), the design command, examples/."""

from __future__ import annotations

import importlib.util
import io
import json
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.io

from cabledamp import api
from cabledamp.cli import main
from cabledamp.control.embedded import design_embedded_controller, linear_loop
from cabledamp.numerics.controller_functions import controller_function

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def stand():
    return api.load_params(k_L=2.0e4, F_pre=15.0, Ts=5e-4)


@pytest.fixture(scope="module")
def models(stand):
    return api.linear_models(stand)


def _modes(poles):
    return sorted((abs(p) / (2 * np.pi), -p.real / abs(p)) for p in poles if p.imag > 1e-9 * abs(p))


def test_load_params_applies_overrides_and_checks_them():
    assert api.load_params(k_L=3e4)["k_L"] == 3e4
    with pytest.raises(api_input_error()):
        api.load_params(k_L=-1.0)


def api_input_error():
    from cabledamp.core.errors import InputError

    return InputError


def test_statespace_objects_have_named_signals(models):
    assert models["torque"].input_labels == ["i1", "i2", "x", "xd", "w"]
    assert models["torque"].output_labels == ["x_n", "phi1", "phi2"]
    assert models["torque"].state_labels[0] == "x_n"
    assert models["position"].input_labels == ["phi1", "phi2", "x", "w"]
    assert models["controller"].input_labels == ["x_n", "phi1", "phi2", "x"]
    assert models["controller"].output_labels == ["i1", "i2"]
    assert models["controller"].dt == 5e-4 and models["torque"].dt == 0


def test_linear_modes_agree_with_the_symbolic_modal_table():
    """CasADi Jacobians at the rest state vs Eqs. (31), (35) from the sympy path (the paper's
    linear model has no preload: F_pre -> 0; 20 N shifts the modes by about 0.3 %)."""
    stand = api.load_params(k_L=2.0e4, F_pre=1e-4)
    models = api.linear_models(stand, which=("torque", "position"))
    table = api.modes(stand)
    for name, key in (("torque", "torque_mode"), ("position", "position_mode")):
        got = _modes(models[name].poles())
        want = [(m["f_hz"], m["zeta"]) for m in table[key]]
        assert len(got) == len(want)
        for (f, z), (fw, zw) in zip(got, want, strict=True):
            assert abs(f / fw - 1) < 1e-5 and abs(z - zw) < 1e-5, (name, f, fw, z, zw)


def test_controller_is_the_generated_function_about_its_operating_point(stand, models):
    design = design_embedded_controller(stand)
    step = controller_function(design).step
    y_op = np.asarray(design.info["y_op"])
    s0 = np.asarray(design.s0)
    rng = np.random.default_rng(3)
    dy, ds = 1e-6 * rng.normal(size=4), 1e-6 * rng.normal(size=len(s0))
    u0, sn0 = (np.array(v).ravel() for v in step(y_op, s0))
    u1, sn1 = (np.array(v).ravel() for v in step(y_op + dy, s0 + ds))
    ctrl = models["controller"]
    np.testing.assert_allclose(u1 - u0, ctrl.C @ ds + ctrl.D @ dy, rtol=1e-7, atol=1e-14)
    np.testing.assert_allclose(sn1 - sn0, ctrl.A @ ds + ctrl.B @ dy, rtol=1e-7, atol=1e-14)


def test_closed_loop_is_plant_and_controller_connected(stand, models):
    """Exported loop = python-control's interconnection = the design's own sampled loop."""
    loop = models["closed-loop"]
    plant = control.c2d(models["torque"], models["controller"].dt, "zoh")
    joined = control.interconnect(
        [plant, models["controller"]],
        inplist=["w"],
        outlist=["x_n", "i1", "i2"],
        check_unused=False,
    )
    key = lambda p: (round(p.real, 9), round(p.imag, 9))  # noqa: E731
    got = sorted(loop.poles(), key=key)
    np.testing.assert_allclose(got, sorted(joined.poles(), key=key), atol=1e-8)
    own = linear_loop(design_embedded_controller(stand))["A"]
    want = sorted([*np.linalg.eigvals(own), 0.0], key=key)  # + the previous cart position
    np.testing.assert_allclose(got, want, atol=1e-8)
    assert np.max(np.abs(got)) < 1.0
    f = np.array([5.0, 20.0])
    w = np.exp(2j * np.pi * f * loop.dt)
    np.testing.assert_allclose(loop(w)[0, 0], joined(w)[0, 0], rtol=1e-6)


@pytest.mark.parametrize("fmt", ["json", "mat", "npz"])
def test_export_linear_files_read_back(tmp_path, models, fmt):
    out = tmp_path / f"t.{fmt}"
    args = ["export-linear", "--set", "k_L=2e4", "--set", "F_pre=15", "--set", "Ts=5e-4"]
    assert main([*args, "--model", "torque", "--out", str(out)]) == 0
    if fmt == "json":
        data = json.loads(out.read_text())
        inputs = data["inputs"]
    elif fmt == "mat":
        data = scipy.io.loadmat(io.BytesIO(out.read_bytes()))
        inputs = [str(np.squeeze(v)) for v in data["inputs"].ravel()]
    else:
        data = np.load(out)
        inputs = list(data["inputs"])
    np.testing.assert_allclose(np.asarray(data["A"]), models["torque"].A, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(data["B"]), models["torque"].B, rtol=1e-12)
    assert inputs == ["i1", "i2", "x", "xd", "w"]


def test_export_linear_refuses_a_wrong_suffix(tmp_path):
    assert main(["export-linear", "--format", "mat", "--out", str(tmp_path / "x.json")]) == 2
    assert not (tmp_path / "x.json").exists()


def test_design_default_is_the_embedded_controllers_gain(stand, tmp_path):
    des = api.design(stand)
    info = design_embedded_controller(stand).info
    np.testing.assert_allclose(des.K_d, info["K_d"], rtol=1e-9)
    js = tmp_path / "d.json"
    assert main(["design", "--poles", "25,32,45", "--zeta", "0.6", "--json", str(js)]) == 0
    got = json.loads(js.read_text())
    assert [round(m["f_hz"], 6) for m in got["modes_discrete"]] == [25.0, 32.0, 45.0]
    assert all(abs(m["zeta"] - 0.6) < 1e-6 for m in got["modes_discrete"])
    assert main(["design", "--poles", "30,35"]) == 2
    assert main(["design", "--poles", "300,350,400"]) == 2  # |s| Ts > 1 at 1 kHz


def test_the_bring_your_own_stand_example_runs(tmp_path):
    spec = importlib.util.spec_from_file_location(
        "example", ROOT / "examples" / "bring_your_own_stand.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    summary = mod.main(tmp_path / "stand", duration=12.0)
    for key, true in summary["true"].items():
        assert abs(summary["identified"][key] / true - 1) < 0.05, key
    assert summary["max_abs_pole"] < 1.0
    assert (tmp_path / "stand" / "generated" / "controller.c").is_file()
    assert "k_L = " in (tmp_path / "stand" / "identified.toml").read_text()
