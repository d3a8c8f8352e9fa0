"""The Python interface, the linear models (export-linear), the design command, examples/."""

from __future__ import annotations

import ctypes
import importlib.util
import io
import json
import os
import subprocess
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.io

from cabledamp import api
from cabledamp.cli import main
from cabledamp.control.embedded import design_embedded_controller, state_names
from cabledamp.control.loop import linear_loop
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
    """The exported controller = the Jacobians of the generated step at info.s_op (started,
    no fault), on the design's own state names; the bookkeeping after x_prev is held."""
    design = design_embedded_controller(stand)
    info = design.info
    ctrl = models["controller"]
    names = list(info.s_names)
    assert ctrl.state_labels == names[: names.index("x_prev") + 1]
    assert ctrl.input_labels == list(info.y_names)
    keep = [names.index(q) for q in ctrl.state_labels]
    step = controller_function(design).step
    y_op, s_op = np.asarray(info.y_op), np.asarray(info.s_op)
    rng = np.random.default_rng(3)
    dy, ds = 1e-6 * rng.normal(size=4), np.zeros(len(names))
    ds[keep] = 1e-6 * rng.normal(size=len(keep))
    u0, sn0 = (np.array(v).ravel() for v in step(y_op, s_op))
    u1, sn1 = (np.array(v).ravel() for v in step(y_op + dy, s_op + ds))
    np.testing.assert_allclose(u1 - u0, ctrl.C @ ds[keep] + ctrl.D @ dy, rtol=1e-7, atol=1e-14)
    np.testing.assert_allclose(
        (sn1 - sn0)[keep], ctrl.A @ ds[keep] + ctrl.B @ dy, rtol=1e-7, atol=1e-14
    )
    for q in ("started", "n_faults", "x_n_ref", "phi1_ref", "phi2_ref"):  # a valid sample
        assert sn1[names.index(q)] == s_op[names.index(q)], q
    # not s0: there the first sample becomes the operating point, so u does not depend on y
    s0 = np.asarray(design.s0)
    u_first = np.array(step(y_op + 1e-4 * np.ones(4), s0)[0]).ravel()
    np.testing.assert_allclose(u_first, info.u_pre, atol=1e-12)
    assert np.abs(ctrl.D).max() > 1.0


def _delayed_plant(models, nd: int):
    """The sampled torque-mode plant and a pure delay of nd samples on the commanded currents."""
    dt = models["controller"].dt
    drive = ["i1_drive", "i2_drive"]
    plant = control.ss(control.c2d(models["torque"], dt, "zoh"), inputs=[*drive, "x", "xd", "w"])
    z_nd = control.ss(control.tf([1.0], [1.0] + [0.0] * nd, dt))
    delay = control.ss(control.append(z_nd, z_nd), inputs=["i1", "i2"], outputs=drive)
    return plant, delay


def test_closed_loop_is_plant_and_controller_connected(stand, models):
    """Exported loop = python-control's interconnection (plant, I/O delay, controller) = the
    design's own sampled loop (`loop.linear_loop`)."""
    design = design_embedded_controller(stand)
    nd = design.info.n_delay
    assert nd == 1
    loop = models["closed-loop"]
    plant, delay = _delayed_plant(models, nd)
    joined = control.interconnect(
        [plant, delay, models["controller"]],
        inplist=["w"],
        outlist=["x_n", "i1", "i2"],
        check_unused=False,
    )
    assert loop.nstates == joined.nstates == 6 + 2 * nd + models["controller"].nstates
    key = lambda p: (round(p.real, 9), round(p.imag, 9))  # noqa: E731
    got = sorted(loop.poles(), key=key)
    np.testing.assert_allclose(got, sorted(joined.poles(), key=key), atol=1e-8)
    own = linear_loop(design).system.A
    want = sorted([*np.linalg.eigvals(own), 0.0], key=key)  # + the previous cart position
    np.testing.assert_allclose(got, want, atol=1e-8)
    assert np.max(np.abs(got)) < 1.0
    f = np.array([5.0, 20.0])
    w = np.exp(2j * np.pi * f * loop.dt)
    np.testing.assert_allclose(loop(w)[0, 0], joined(w)[0, 0], rtol=1e-6)
    # without the delay the same controller gives another loop (the delay is in the model)
    no_delay = control.interconnect(
        [control.ss(plant, inputs=["i1", "i2", "x", "xd", "w"]), models["controller"]],
        inplist=["w"],
        outlist=["x_n", "i1", "i2"],
        check_unused=False,
    )
    assert abs(no_delay(w[1])[0, 0] / loop(w[1])[0, 0] - 1) > 1e-3


@pytest.mark.parametrize(
    "extra", [{"n_delay": 0.0}, {"n_delay": 2.0}, {"T_a1": 1e-3, "T_a2": 2e-3}], ids=str
)
@pytest.mark.slow
def test_closed_loop_follows_the_delay_and_the_lag(stand, extra):
    """Other delays and the current-loop lag: the exported loop is still the design's own."""
    p = {**stand, **extra}
    design = design_embedded_controller(p)
    loop = api.linear_models(p, which=("closed-loop",))["closed-loop"]
    nd, n = design.info.n_delay, len(design.info.states)
    assert loop.state_labels[: n + 2 * nd] == [
        *design.info.states,
        *(f"i{i}_way{j}" for j in range(1, nd + 1) for i in (1, 2)),
    ]
    own = linear_loop(design).system
    got, want = loop.poles(), [*np.linalg.eigvals(own.A), 0.0]
    # the delay's poles at z = 0 form Jordan blocks (computed to ~eps^(1/k)): count them
    assert sum(abs(z) < 1e-3 for z in got) == sum(abs(z) < 1e-3 for z in want)
    key = lambda p: (round(p.real, 8), round(p.imag, 8))  # noqa: E731
    big = lambda ps: sorted((z for z in ps if abs(z) >= 1e-3), key=key)  # noqa: E731
    np.testing.assert_allclose(big(got), big(want), atol=1e-8)
    z = np.exp(2j * np.pi * np.array([5.0, 20.0]) * design.Ts)
    H = [own.C @ np.linalg.solve(zk * np.eye(len(own.A)) - own.A, own.B) for zk in z]
    np.testing.assert_allclose(loop(z)[0, 0], np.ravel(H), rtol=1e-6)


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


@pytest.mark.slow
def test_design_default_is_the_embedded_controllers_gain(stand, tmp_path):
    """`api.design` gives the gain the embedded controller runs for those poles: the
    experiment's by default, any other through the parameter keys design_f1..3, design_zeta."""
    des = api.design(stand)
    info = design_embedded_controller(stand, design="experiment").info
    assert des.K_d.shape == (2, 6 + 2 * info.n_delay)
    np.testing.assert_allclose(des.K_d, info.K_d, rtol=1e-9)
    assert des.gain_states[-2:] == ("u_way1_1", "u_way1_2")
    other = api.design(stand, f_hz=(25.0, 32.0, 45.0), zeta=0.6)
    assert other.parameter_keys == {
        "design_f1": 25.0,
        "design_f2": 32.0,
        "design_f3": 45.0,
        "design_zeta": 0.6,
    }
    chosen = design_embedded_controller({**stand, **other.parameter_keys}).info
    assert chosen.design == "experiment" and chosen.design_f_hz == (25.0, 32.0, 45.0)
    np.testing.assert_allclose(other.K_d, chosen.K_d, rtol=1e-9)
    assert np.abs(other.K_d - des.K_d).max() > 100.0
    js = tmp_path / "d.json"
    assert main(["design", "--poles", "25,32,45", "--zeta", "0.6", "--json", str(js)]) == 0
    got = json.loads(js.read_text())
    assert [round(m["f_hz"], 6) for m in got["modes_discrete"]] == [25.0, 32.0, 45.0]
    assert all(abs(m["zeta"] - 0.6) < 1e-6 for m in got["modes_discrete"])
    assert sum(abs(complex(*p)) < 1e-6 for p in got["poles_z"]) == 2  # the delay's, z = 0
    assert main(["design", "--poles", "30,35"]) == 2
    assert main(["design", "--poles", "300,350,400"]) == 2  # |s| Ts > 1 at 1 kHz


def test_some_but_not_all_design_keys_is_bad_input(tmp_path, capsys):
    out = tmp_path / "gen"
    assert main(["generate", "--set", "design_f1=30", "--set", "design_f2=35", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "design_f3" in err[0] and "design_zeta" in err[0]
    assert not out.exists()
    keys = ["--set", "design_f1=30", "--set", "design_f2=35", "--set", "design_f3=40"]
    assert main(["design", *keys, "--set", "design_zeta=1.5"]) == 2
    assert "design_zeta" in capsys.readouterr().err
    assert main(["robustness", *keys, "--set", "design_zeta=0.5", "--set", "Ts=1e-2"]) == 2
    assert "too fast" in capsys.readouterr().err


def _c_gain(folder: Path, build: Path, n: int, nd: int) -> np.ndarray:
    """The state-feedback gain of the compiled cabledamp_controller_step, from its outputs.

    u = u_pre - K_z zf - K_u u_way, zf = zhat + M (y - y_op - C zhat): so du/dzhat + du/dy C is
    -[K_z, 0] whatever the observer gain M, and du/du_way is -K_u.
    """
    build.mkdir()
    lib = build / "libcabledamp.so"
    sources = [
        str(folder / f)
        for f in ("plant.c", "controller.c", "cabledamp_controller.c", "cabledamp.c")
    ]
    cc = os.environ.get("CC", "cc")
    subprocess.run(
        [cc, "-std=c99", "-O1", "-shared", "-fPIC", *sources, "-lm", "-o", str(lib)],
        check=True,
        capture_output=True,
    )
    c = ctypes.CDLL(str(lib))
    ns = len(state_names(tuple(f"z{i}" for i in range(n)), nd))
    s0 = (ctypes.c_double * ns).in_dll(c, "cabledamp_controller_s0")
    y_op = np.array((ctypes.c_double * 4).in_dll(c, "cabledamp_controller_y_op"))
    sz = [ctypes.c_longlong() for _ in range(4)]
    assert c.cabledamp_controller_step_work(*(ctypes.byref(v) for v in sz)) == 0
    iw = (ctypes.c_longlong * max(1, sz[2].value))()
    w = (ctypes.c_double * max(1, sz[3].value))()

    def step(y: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        yb, sb = (ctypes.c_double * 4)(*y), (ctypes.c_double * ns)(*s)
        u, sn, fault = (ctypes.c_double * 2)(), (ctypes.c_double * ns)(), (ctypes.c_double * 2)()
        arg = (ctypes.POINTER(ctypes.c_double) * max(2, sz[0].value))(yb, sb)
        res = (ctypes.POINTER(ctypes.c_double) * max(3, sz[1].value))(u, sn, fault)
        assert c.cabledamp_controller_step(arg, res, iw, w, 0) == 0
        assert fault[0] == 0.0
        return np.array(u), np.array(sn)

    _, s_run = step(y_op, np.array(s0))  # the first sample at rest: started at the op
    h = 1e-7

    def du(i: int, of_y: bool) -> np.ndarray:
        d = np.zeros(4 if of_y else ns)
        d[i] = h
        yp, sp_ = (y_op + d, s_run) if of_y else (y_op, s_run + d)
        ym, sm = (y_op - d, s_run) if of_y else (y_op, s_run - d)
        return (step(yp, sp_)[0] - step(ym, sm)[0]) / (2 * h)

    dz = np.array([du(i, False) for i in range(n + 1)]).T
    dy = np.array([du(i, True) for i in range(3)]).T
    dway = np.array([du(n + 1 + i, False) for i in range(2 * nd)]).T
    Kz = -dz[:, :n]
    Kz[:, :3] -= dy  # C = [I_3, 0]: y_j measures zhat_j for j < 3
    assert np.abs(dz[:, n]).max() < 1e-6  # the tip-force estimate is not fed back
    return np.hstack([Kz, -dway])


@pytest.mark.slow
def test_design_out_is_what_generate_embeds(tmp_path, monkeypatch):
    """cabledamp design --out P.toml; cabledamp generate --params P.toml: the compiled
    controller's gain is the design's K_d."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    P, js, gen = tmp_path / "P.toml", tmp_path / "d.json", tmp_path / "gen"
    assert (
        main(["design", "--poles", "25,32,45", "--zeta", "0.6", "--out", str(P), "--json", str(js)])
        == 0
    )
    K_d = np.asarray(json.loads(js.read_text())["K_d"])
    assert main(["generate", "--params", str(P), "--out", str(gen)]) == 0
    assert "design_zeta = 0.6" in (gen / "parameters.toml").read_text()
    got = _c_gain(gen, tmp_path / "build", 6, 1)
    np.testing.assert_allclose(got, K_d, rtol=1e-5, atol=1e-6 * np.abs(K_d).max())
    lqg = np.asarray(design_embedded_controller(api.load_params()).info.K_d)
    assert np.abs(got - lqg).max() > 100.0


@pytest.mark.slow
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
    assert "design_zeta = 0.5" in (tmp_path / "stand" / "generated" / "parameters.toml").read_text()
    chosen = api.load_params(tmp_path / "stand" / "design.toml")
    K_d = design_embedded_controller(chosen).info.K_d
    np.testing.assert_allclose(summary["K_d"], K_d, rtol=1e-9)


@pytest.mark.slow
def test_the_diagnoses_as_functions_write_what_the_command_writes(tmp_path, capsys):
    """`api.diagnose` and `api.diagnose_closed_loop` give the command's result; their files
    (`api.write_diagnosis`) are the command's, the JSON strict."""
    from fixtures import strict_json

    from cabledamp.core.records import write_record
    from cabledamp.numerics.experiments import preload_currents, sweep_experiment

    params = {**api.load_params(), "tau_c1": 0.03, "tau_c2": 0.03}
    cols = sweep_experiment(params, 1, duration=8.0, amplitude=abs(preload_currents(params)[0]))
    path = tmp_path / "friction.csv"
    write_record(path, cols)
    diag = api.diagnose(path, workers=1)
    assert diag.missing_effects == ["coulomb_friction"]
    lines = api.write_diagnosis(diag, json=tmp_path / "api.json", out_params=tmp_path / "x.toml")
    assert lines == []
    got = strict_json((tmp_path / "api.json").read_text())
    assert main(["diagnose", "--data", str(path), "--json", str(tmp_path / "cli.json")]) == 0
    cli = strict_json((tmp_path / "cli.json").read_text())
    for key in ("workflow", "missing_effects", "gap_before", "gap_after", "parameters", "rounds"):
        assert got[key] == cli[key], key
    assert api.load_params(tmp_path / "x.toml")["tau_c1"] == pytest.approx(0.03, rel=0.1)

    from cabledamp.control.shaker import ShakerTest, shaker_experiment

    p = api.load_params(ROOT / "generated" / "parameters.toml")
    lag = {**p, "T_a1": 2.5e-3, "T_a2": 2.5e-3}
    loop = shaker_experiment(lag, design_embedded_controller(p), ShakerTest(duration=12.0))
    diag = api.diagnose_closed_loop(loop, ROOT / "generated", workers=1)
    assert diag.missing_effects[0] == "actuator_lag"
    assert [d.label for d in diag.damping][:2] == ["record", "model before"]
    api.write_diagnosis(diag, json=tmp_path / "loop.json")
    got = strict_json((tmp_path / "loop.json").read_text())
    assert got["workflow"] == "closed_loop" and got["closed_loop"]["damping"]
    assert got["rounds"][0]["added"] == "actuator_lag"
