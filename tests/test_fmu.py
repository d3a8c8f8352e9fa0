"""FMI 2.0 export: validation, agreement with the Python simulation, parameters, rebuild, GUID.

Everything runs on a parameter set other than the bundled defaults (heavier beam, softer and
less damped cables, moved drive-1 pulley, bigger drive-2 pulley, controller at 500 Hz).

Tolerances:
* Co-Simulation against `cabledamp.numerics.simulate.simulate` with the same inputs held over each
  step:
  both integrate the same CasADi expression graph with the classical RK4 in the same substeps
  (cs_max_step = 1e-4 s, 10 per 1 ms step), so they differ by floating-point rounding only;
  the bound is 1e-9 of the signal's peak.
* Model Exchange with CVode (rtol 1e-9, absolute tolerance rtol x the FMU's state nominals):
  CVode controls the local error; restarted at every input step over 500 steps its global error
  on this model is measured at ~5e-7 of the peak; the Python reference (RK4 at 1e-4 s, |lambda| h
  <= 0.02) is exact to ~1e-9.  The bound is 1e-5 of the peak: 20x the measured error, 10^4x below
  a wrong input hold (one step of lag gives ~1e-2).
* The closed loop (its controller's current reaching the drives one sample later, the design's
  I/O delay) against `cabledamp.control.closed_loop.simulate_embedded` and against a loop
  written out in the test: the same controller step and RK4 substeps, so the Co-Simulation
  bound is again 1e-9 (measured ~3e-15); one sample more or less of delay moves x_n by ~5e-2 of
  its range.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.validation import validate_fmu
from fmu_support import (
    CS_TOL,
    ME_RTOL,
    ME_TOL,
    PLANT_INPUTS,
    T_PLANT,
    H,
    at_grid,
    held_reference,
    model_exchange,
    plant_signals,
    rebuilt_by_fmpy,
    rel_err,
    table,
)

from cabledamp.cli import main
from cabledamp.codegen.fmu import (
    DEFAULT_CS_MAX_STEP,
    STRICT_FLAGS,
    build_binary,
    content_guid,
    export_fmu,
    fmi_include_dir,
    fmu_sources,
)
from cabledamp.control.closed_loop import simulate_embedded
from cabledamp.control.embedded import design_embedded_controller
from cabledamp.core.params import PARAMETER_KEYS
from cabledamp.derivation.effects import build_model
from cabledamp.derivation.parameters import to_toml, validate
from cabledamp.numerics.controller_functions import controller_function
from cabledamp.numerics.simulate import Trajectory, cable_forces, equilibrium, simulate

# ---------------------------------------------------------------------------- the files


def test_fmpy_validation_reports_no_problems(plant_fmu, loop_fmu):
    assert validate_fmu(str(plant_fmu.path)) == []
    assert validate_fmu(str(loop_fmu.path)) == []


def test_build_description_is_valid_and_lists_the_sources(plant_fmu, tmp_path):
    import fmpy
    from lxml import etree

    xsd = Path(fmpy.__file__).parent / "schema" / "fmi3" / "fmi3BuildDescription.xsd"
    schema = etree.XMLSchema(file=str(xsd))
    with zipfile.ZipFile(plant_fmu.path) as zf:
        names = set(zf.namelist())
        root = etree.fromstring(zf.read("sources/buildDescription.xml"))
    assert schema.validate(root), schema.error_log
    listed = {f.get("name") for f in root.iter("SourceFile")}
    assert listed and all(f"sources/{n}" in names for n in listed)
    assert f"binaries/linux64/{plant_fmu.model_identifier}.so" in names


def test_model_description_variables(alt_params, plant_fmu, loop_fmu):
    md = read_model_description(str(plant_fmu.path))
    v = {x.name: x for x in md.modelVariables}
    # every parameter-file key: tunable, with unit (where it has one), description, start value
    for key in PARAMETER_KEYS:
        var = v[key.name]
        assert (var.causality, var.variability, var.initial) == ("parameter", "tunable", "exact")
        assert float(var.start) == alt_params[key.name]
        assert var.unit == key.unit and var.description == key.meaning
    for name in PLANT_INPUTS:
        assert v[name].causality == "input"
    for name in ("x_n", "phi1", "phi2", "F_1", "F_2"):
        assert v[name].causality == "output"
    states = [d.variable.derivative.name for d in md.derivatives]
    assert states == ["x_n", "phi1", "phi2", "xd_n", "phid1", "phid2"]
    assert {u.name for u in md.unitDefinitions} >= {"m", "rad", "A", "N", "m/s^2", "N m/A"}
    assert md.guid == plant_fmu.guid
    # ModelStructure: der(phid1) = (k_t1 i1 - F_1 r_1 - b_M1 phid1)/I_1 depends on i1, not i2
    der_phid1 = next(d for d in md.derivatives if d.variable.name == "der(phid1)")
    assert v["i1"] in der_phid1.dependencies and v["i2"] not in der_phid1.dependencies
    der_xn = next(d for d in md.derivatives if d.variable.name == "der(x_n)")
    assert der_xn.dependencies == [v["xd_n"]]
    # closed loop: currents are the controller's discrete outputs, inputs x, xd, w
    lmd = read_model_description(str(loop_fmu.path))
    lv = {x.name: x for x in lmd.modelVariables}
    assert [x.name for x in lmd.modelVariables if x.causality == "input"] == ["x", "xd", "w"]
    for name in ("i1", "i2"):
        assert (lv[name].causality, lv[name].variability) == ("output", "discrete")
    assert lv["x_n"].causality == "output"
    assert float(lv["controller.Ts"].start) == loop_fmu.ts
    # the commands on their way to the drives (the design's one sample of I/O delay) are
    # discrete states that start at the preload; the current then depends on no input or state
    u_pre = design_embedded_controller(alt_params).info.u_pre
    delayed = [x for x in lmd.modelVariables if x.name.startswith("io_delay.")]
    assert [x.name for x in delayed] == ["io_delay.i1_1", "io_delay.i2_1"]
    for x, u in zip(delayed, u_pre, strict=True):
        assert (x.causality, x.variability, x.unit) == ("local", "discrete", "A")
        assert float(x.start) == u
    for out in lmd.outputs:
        if out.variable.name in ("i1", "i2"):
            assert out.dependencies == []


def test_binary_allocates_nothing_itself(plant_fmu, loop_fmu, tmp_path):
    """The shared library imports no allocator: all memory comes from the host's callbacks."""
    for fmu in (plant_fmu, loop_fmu):
        with zipfile.ZipFile(fmu.path) as zf:
            so = tmp_path / f"{fmu.model_identifier}.so"
            so.write_bytes(zf.read(f"binaries/linux64/{fmu.model_identifier}.so"))
        undefined = subprocess.run(
            ["nm", "-D", "--undefined-only", str(so)], capture_output=True, text=True, check=True
        ).stdout
        imported = set(re.findall(r"\b(\w+)(?:@\S*)?$", undefined, re.MULTILINE))
        assert imported.isdisjoint({"malloc", "calloc", "realloc", "free", "strdup"})
        exported = subprocess.run(
            ["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True, check=True
        ).stdout
        names = set(re.findall(r"\b(fmi2\w+)", exported))
        assert {"fmi2Instantiate", "fmi2DoStep", "fmi2GetDerivatives"} <= names


# ---------------------------------------------------------------------------- the plant


@pytest.mark.slow
def test_co_simulation_matches_python_simulation(alt_params, plant_fmu):
    t = np.arange(0.0, T_PLANT + H / 2, H)
    u, d = plant_signals(t)
    ref = held_reference(alt_params, t, u, d, np.zeros(6))
    tab = table(t, [*u.T, *d.T], PLANT_INPUTS)
    cs = simulate_fmu(
        str(plant_fmu.path),
        fmi_type="CoSimulation",
        stop_time=T_PLANT,
        input=tab,
        output_interval=H,
        output=["x_n", "phi1", "phi2", "F_1", "F_2"],
    )
    assert len(cs) == len(t)
    for j, name in enumerate(("x_n", "phi1", "phi2")):
        scale = np.max(np.abs(ref[:, j]))
        assert scale > 0
        assert rel_err(cs[name], ref[:, j], scale) < CS_TOL
    # cable tensions: the model's Eq. (2) on the reference trajectory
    model = build_model(alt_params)
    traj = Trajectory(t, ref, tuple(str(z) for z in model.states))
    F = cable_forces(alt_params, traj, model)
    for j, name in enumerate(("F_1", "F_2")):
        assert rel_err(cs[name], F[:, j], np.max(np.abs(F[:, j]))) < CS_TOL


@pytest.mark.slow
def test_model_exchange_cvode_matches_python_simulation(alt_params, plant_fmu):
    t = np.arange(0.0, T_PLANT + H / 2, H)
    u, d = plant_signals(t)
    ref = held_reference(alt_params, t, u, d, np.zeros(6))
    # FMPy's CVode loop applies continuous inputs only at output points without a solver
    # restart; as steps (input events) the inputs are held exactly as in the reference
    tab = table(t, [*u.T, *d.T], PLANT_INPUTS, steps=True)
    me = model_exchange(
        plant_fmu.path,
        stop_time=T_PLANT,
        input=tab,
        output_interval=H,
        output=["x_n", "phi1", "phi2"],
    )
    for j, name in enumerate(("x_n", "phi1", "phi2")):
        scale = np.max(np.abs(ref[:, j]))
        assert rel_err(at_grid(me, t, name), ref[:, j], scale) < ME_TOL


@pytest.mark.parametrize("fmi_type", ["CoSimulation", "ModelExchange"])
@pytest.mark.slow
def test_parameter_change_through_start_values(alt_params, plant_fmu, fmi_type):
    """Stiffer beam and a raised drive-1 pulley: the FMU follows the Python model with them."""
    changed = validate({**alt_params, "k": 1.6 * alt_params["k"], "y_1": 0.12}, "changed")
    t = np.arange(0.0, 0.3 + H / 2, H)
    u, d = plant_signals(t)
    tab = table(t, [*u.T, *d.T], PLANT_INPUTS, steps=fmi_type == "ModelExchange")
    res = simulate_fmu(
        str(plant_fmu.path),
        fmi_type=fmi_type,
        relative_tolerance=ME_RTOL,
        stop_time=0.3,
        input=tab,
        output_interval=H,
        start_values={"k": changed["k"], "y_1": changed["y_1"]},
        output=["x_n", "phi1"],
    )
    new = held_reference(changed, t, u, d, np.zeros(6))
    old = held_reference(alt_params, t, u, d, np.zeros(6))
    tol = CS_TOL if fmi_type == "CoSimulation" else ME_TOL
    got = res["x_n"] if fmi_type == "CoSimulation" else at_grid(res, t, "x_n")
    scale = np.max(np.abs(new[:, 0]))
    assert rel_err(new[:, 0], old[:, 0], scale) > 0.05  # the change matters
    assert rel_err(got, new[:, 0], scale) < tol


def test_rebuilt_from_its_own_sources_gives_the_same_results(plant_fmu, tmp_path):
    """FMPy's CMake build from sources/ and the wrapper's strict build both reproduce the FMU."""
    unzipped, binary = rebuilt_by_fmpy(plant_fmu.path, plant_fmu.model_identifier, tmp_path)
    start = {"w": 0.8, "i1": 0.6, "i2": -0.4, "b_L": 60.0}
    kwargs = dict(stop_time=0.2, output_interval=H, start_values=start, output=["x_n", "F_2"])
    original = simulate_fmu(str(plant_fmu.path), fmi_type="CoSimulation", **kwargs)
    rebuilt = simulate_fmu(str(unzipped), fmi_type="CoSimulation", **kwargs)
    assert np.max(np.abs(original["x_n"])) > 0
    np.testing.assert_allclose(rebuilt["x_n"], original["x_n"], rtol=1e-12, atol=0)
    np.testing.assert_allclose(rebuilt["F_2"], original["F_2"], rtol=1e-12, atol=1e-15)
    # the strict warning flags on the same sources
    strict = build_binary(unzipped / "sources", plant_fmu.model_identifier, tmp_path / "s.so")
    shutil.copyfile(strict, binary)
    again = simulate_fmu(str(unzipped), fmi_type="CoSimulation", **kwargs)
    np.testing.assert_array_equal(again["x_n"], original["x_n"])


# ---------------------------------------------------------------------------- the closed loop


def loop_reference(params, t, w, x, xd):
    """Controller at t_k on y(t_k) (the codegen's CasADi controller), its current reaching the
    drives n_delay samples later (the preload until then), plant by `simulate`: written out
    here, independent of the loop functions."""
    des = design_embedded_controller(params)
    ctrl = controller_function(des)
    model = build_model(params)
    substeps = int(np.ceil(ctrl.Ts / DEFAULT_CS_MAX_STEP - 1e-9))  # the FMU's RK4 substeps
    u_pre = np.asarray(des.info.u_pre, float)
    xs = [equilibrium(model, params, u_pre)]
    s = np.asarray(ctrl.s0, float)
    way = [u_pre] * int(des.info.n_delay)  # commands on their way, oldest first
    us = []
    for k in range(len(t) - 1):
        y = np.array([xs[-1][0], xs[-1][1], xs[-1][2], x[k]])
        u_cmd, s = (np.array(v).ravel() for v in ctrl.step(y, s))
        way.append(u_cmd)
        uk = way.pop(0)
        us.append(uk)
        dk = np.vstack([[x[k], xd[k], w[k]]] * 2)
        tr = simulate(
            params, t[k : k + 2], np.vstack([uk, uk]), dk, x0=xs[-1], model=model, substeps=substeps
        )
        xs.append(tr.states[-1])
    return np.array(xs), np.array(us), ctrl.Ts


def test_closed_loop_reproduces_simulate_embedded(alt_params, loop_fmu):
    """Co-Simulation against `simulate_embedded` (the design's I/O delay): the same CasADi
    controller step behind the same delay line, the same RK4 in the same substeps, w and the
    cart position held over each sample (so xd = 0): they differ by rounding (measured ~3e-15
    of the range of x_n and ~2e-13 A; one sample more or less of delay gives ~5e-2)."""
    des = design_embedded_controller(alt_params)
    Ts = float(des.Ts)
    assert Ts == loop_fmu.ts and des.info.n_delay == 1
    n = int(round(0.3 / Ts))
    t = np.arange(n + 1) * Ts

    def held(f):
        return lambda tt: f(np.floor(np.asarray(tt, float) / Ts + 1e-9) * Ts)

    w = held(lambda tt: 1.0 + 2.0 * np.sin(2 * np.pi * 20 * tt))
    x = held(lambda tt: 2e-4 * np.sin(2 * np.pi * 3 * tt))
    substeps = int(np.ceil(Ts / DEFAULT_CS_MAX_STEP - 1e-9))  # the FMU's RK4 substeps
    ref = simulate_embedded(alt_params, des, n + 1, w, x, substeps=substeps)
    scale = float(np.ptp(ref.x_n))
    assert scale > 1e-6  # the loop is excited
    out = ["x_n", "phi1", "i1", "i2", "io_delay.i1_1", "io_delay.i2_1"]
    cs = simulate_fmu(
        str(loop_fmu.path),
        fmi_type="CoSimulation",
        stop_time=t[-1],
        input=table(t, [w(t), x(t), 0.0 * t], ["w", "x", "xd"]),
        output_interval=Ts,
        output=out,
    )
    assert rel_err(cs["x_n"], ref.x_n, scale) < CS_TOL
    assert rel_err(cs["phi1"], ref.traj["phi1"], float(np.ptp(ref.traj["phi1"]))) < CS_TOL
    for j, name in enumerate(("i1", "i2")):
        # the preload over the first sample, then the command of the sample before
        assert cs[name][0] == des.info.u_pre[j]
        assert rel_err(cs[name][:-1], ref.u[:-1, j], np.max(np.abs(ref.u[:, j]))) < CS_TOL
        # one sample of delay: the command on its way is the current of the coming sample
        assert np.array_equal(cs[f"io_delay.{name}_1"], cs[name])
    # the command on its way is a state: a start value of it is the first sample's current
    started = simulate_fmu(
        str(loop_fmu.path),
        fmi_type="CoSimulation",
        stop_time=2 * Ts,
        start_values={"io_delay.i1_1": 1.25},
        output_interval=Ts,
        output=["i1"],
    )
    assert started["i1"][0] == 1.25 and started["i1"][1] == pytest.approx(ref.u[1, 0], rel=1e-9)


@pytest.mark.slow
def test_closed_loop_matches_python_loop(alt_params, loop_fmu):
    Ts = loop_fmu.ts
    n = int(round(0.3 / Ts))
    t = np.arange(n + 1) * Ts
    w = 1.0 + 2.0 * np.sin(2 * np.pi * 20 * t)
    x = 2e-4 * np.sin(2 * np.pi * 3 * t)
    xd = 2e-4 * 2 * np.pi * 3 * np.cos(2 * np.pi * 3 * t)
    X, U, Ts_ref = loop_reference(alt_params, t, w, x, xd)
    assert Ts_ref == Ts
    scale = np.max(np.abs(X[:, 0] - X[0, 0]))
    assert scale > 1e-6  # the loop is excited
    out = ["x_n", "phi1", "i1", "i2"]
    # Co-Simulation, one communication step per sample: the controller runs inside doStep
    cs = simulate_fmu(
        str(loop_fmu.path),
        fmi_type="CoSimulation",
        stop_time=t[-1],
        input=table(t, [w, x, xd], ["w", "x", "xd"]),
        output_interval=Ts,
        output=out,
    )
    assert rel_err(cs["x_n"], X[:, 0], scale) < CS_TOL
    assert rel_err(cs["i1"][:-1], U[:, 0], np.max(np.abs(U[:, 0]))) < CS_TOL
    # Model Exchange: the samples are time events, u and the controller state discrete
    me = model_exchange(
        loop_fmu.path,
        stop_time=t[-1],
        input=table(t, [w, x, xd], ["w", "x", "xd"], steps=True),
        output_interval=Ts,
        output=out,
    )
    assert rel_err(at_grid(me, t, "x_n"), X[:, 0], scale) < ME_TOL
    # after each sample's event the held current is the command of the sample before
    after = [int(np.flatnonzero(np.isclose(me["time"], tk, rtol=0, atol=1e-12))[-1]) for tk in t]
    i2 = np.asarray(me["i2"])[after][:-1]
    assert rel_err(i2, U[:, 1], np.max(np.abs(U[:, 1]))) < ME_TOL


# ---------------------------------------------------------------------------- determinism, CLI


def test_guid_and_sources_are_deterministic(alt_params, plant_fmu):
    a = fmu_sources(alt_params)
    b = fmu_sources(dict(alt_params))
    assert a.guid == b.guid == plant_fmu.guid
    assert a.files == b.files
    assert re.fullmatch(r"\{[0-9a-f]{8}(-[0-9a-f]{4}){3}-[0-9a-f]{12}\}", a.guid)
    # the FMU holds exactly these bytes, and its C carries the same GUID as its XML
    with zipfile.ZipFile(plant_fmu.path) as zf:
        for name, data in a.files.items():
            assert zf.read(name) == data
        config = zf.read("sources/cabledamp_fmu_config.h").decode()
    assert f'#define CD_GUID "{a.guid}"' in config
    # the GUID is a function of the content: rendering with an empty GUID gives it back
    blank = {k: v.replace(a.guid.encode(), b"") for k, v in a.files.items()}
    assert content_guid(blank) == a.guid
    # another parameter value, another GUID
    c = fmu_sources({**alt_params, "b": alt_params["b"] * 1.5})
    assert c.guid != a.guid


def test_strict_warning_flags_on_the_wrapper(plant_fmu, tmp_path):
    with zipfile.ZipFile(plant_fmu.path) as zf:
        zf.extractall(tmp_path)
    wrapper = tmp_path / "sources" / f"{plant_fmu.model_identifier}.c"
    proc = subprocess.run(
        [
            "gcc",
            *STRICT_FLAGS,
            f"-I{fmi_include_dir()}",
            "-c",
            str(wrapper),
            "-o",
            str(tmp_path / "w.o"),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    # the same flags turn a warning into an error
    bad = tmp_path / "bad.c"
    bad.write_text("int f(void);\nint f(void) { int unused; return 0; }\n")
    proc = subprocess.run(
        ["gcc", *STRICT_FLAGS, "-c", str(bad), "-o", str(tmp_path / "bad.o")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode != 0 and "unused" in proc.stderr


def test_cli_export_and_bad_input(alt_params, plant_fmu, tmp_path, capsys):
    pfile = tmp_path / "p.toml"
    pfile.write_text(to_toml(alt_params))
    out = tmp_path / "cli.fmu"
    js = tmp_path / "r.json"
    assert main(["export-fmu", "--params", str(pfile), "--out", str(out), "--json", str(js)]) == 0
    result = json.loads(js.read_text())
    assert result["guid"] == read_model_description(str(out)).guid
    assert result["fmi_types"] == ["ModelExchange", "CoSimulation"]
    assert "binaries/linux64/cabledamp_plant.so" in result["files"]
    # the parameter file round-trips: the same FMU, byte for byte (binary included)
    assert out.read_bytes() == plant_fmu.path.read_bytes()
    bad = tmp_path / "bad.fmu"
    assert main(["export-fmu", "--out", str(tmp_path / "x.zip")]) == 2
    pfile.write_text(to_toml({**alt_params, "m": -1.0}))
    assert main(["export-fmu", "--params", str(pfile), "--out", str(bad)]) == 2
    assert not bad.exists()
    err = capsys.readouterr().err
    assert "field 'm'" in err


@pytest.mark.slow
def test_effects_add_states_and_parameters(alt_params, tmp_path):
    """actuator_lag and second_beam_mode: more states and tunable keys; CS still exact."""
    p = validate({**alt_params, "T_a1": 2e-3, "T_a2": 3e-3, "m_2": 0.2, "k_2": 3e4, "b_2": 2.0})
    fmu = export_fmu(p, tmp_path / "effects.fmu")
    assert validate_fmu(str(fmu.path)) == []
    md = read_model_description(str(fmu.path))
    v = {x.name: x for x in md.modelVariables}
    assert md.numberOfContinuousStates == fmu.n_states == 10
    for key in ("T_a1", "T_a2", "m_2", "k_2", "b_2"):
        assert (v[key].causality, v[key].variability) == ("parameter", "tunable")
    assert v["der(M_1lag)"].unit == "N m/s"
    t = np.arange(0.0, 0.2 + H / 2, H)
    u, d = plant_signals(t)
    ref = held_reference(p, t, u, d, np.zeros(10))
    cs = simulate_fmu(
        str(fmu.path),
        fmi_type="CoSimulation",
        stop_time=0.2,
        input=table(t, [*u.T, *d.T], PLANT_INPUTS),
        output_interval=H,
        output=["x_n", "q_2"],
    )
    names = [str(z) for z in build_model(p).states]
    for name in ("x_n", "q_2"):
        col = ref[:, names.index(name)]
        assert rel_err(cs[name], col, np.max(np.abs(col))) < CS_TOL


def run_slave(fmu, step, n_steps, inputs, unzipped):
    """Drive the Co-Simulation FMU by hand, the time accumulated as t += step (float drift)."""
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu.path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(
        guid=md.guid,
        unzipDirectory=extract(str(fmu.path), str(unzipped)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="drift",
    )
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setReal([vr[k] for k in inputs], list(inputs.values()))
    slave.exitInitializationMode()
    t, times, xn = 0.0, [0.0], [slave.getReal([vr["x_n"]])[0]]
    for _ in range(n_steps):
        slave.doStep(currentCommunicationPoint=t, communicationStepSize=step)
        t += step
        times.append(t)
        xn.append(slave.getReal([vr["x_n"]])[0])
    slave.terminate()
    slave.freeInstance()
    return np.array(times), np.array(xn)


def test_closed_loop_samples_at_ts_whatever_the_communication_step(loop_fmu, tmp_path):
    """Constant inputs: steps of Ts, 2.5 Ts and 0.3 Ts give the same sampled loop."""
    Ts = loop_fmu.ts
    inputs = {"w": 1.5}
    t1, x1 = run_slave(loop_fmu, Ts, 200, inputs, tmp_path / "a")
    t2, x2 = run_slave(loop_fmu, 2.5 * Ts, 80, inputs, tmp_path / "b")
    t3, x3 = run_slave(loop_fmu, 0.3 * Ts, 600, inputs, tmp_path / "c")
    scale = np.max(np.abs(x1 - x1[0]))
    assert scale > 1e-6
    # RK4 over differently split intervals: truncation error ~1e-9; a sample taken one step
    # early or late would differ by ~1e-2 of the response
    assert rel_err(np.interp(t2, t1, x1)[::2], x2[::2], scale) < 1e-7
    common = t1[::3][t1[::3] <= t3[-1] + 1e-12]  # multiples of 3 Ts, on both grids
    assert rel_err(np.interp(common, t1, x1), np.interp(common, t3, x3), scale) < 1e-7
