"""The controller FMU (export-fmu --controller): the generated controller C alone, Co-Simulation.

On the FMU tests' stand (controller at 500 Hz).  The FMU's C is the generated folder's
controller (the same files), so a communication step of Ts must give the generated C's outputs
bit for bit; the reference is that C (the FMU's own ``sources/controller.c``, compiled here and
called through ctypes) and CasADi's evaluation of the same function (1e-12: rounding of the
virtual machine against the compiled code).

The software-in-the-loop example (plant FMU + controller FMU, examples/sil_controller_plant.py)
is held to 1e-9 of the response and 1e-9 A: both sides evaluate the same CasADi expressions
with the same RK4 in the same substeps, so only rounding separates them (measured: 0 against the
Python loop, ~1e-14 of the range against the closed-loop FMU, both with the design's one
sample of I/O delay); a step taken in the wrong order (one sample more or less of I/O delay)
moves x_n by ~5e-2 of its range.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from fmu_support import compiled_controller, rebuilt_by_fmpy

from cabledamp.cli import main
from cabledamp.codegen.fmu import CONTROLLER_ID, build_binary
from cabledamp.codegen.fmu_controller import CONTROLLER_FILES
from cabledamp.codegen.generate import generate_files
from cabledamp.codegen.sources import Options, build_sources
from cabledamp.control.closed_loop import simulate_embedded
from cabledamp.control.embedded import design_embedded_controller
from cabledamp.derivation.parameters import to_toml
from cabledamp.numerics.controller_functions import controller_function

ROOT = Path(__file__).resolve().parents[1]
Y = ("x_n", "phi1", "phi2", "x")


def _example():
    spec = importlib.util.spec_from_file_location(
        "sil_example", ROOT / "examples" / "sil_controller_plant.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


SIL = _example()


def _states(slave, md):
    names = [v.name for v in md.modelVariables if v.name.startswith("controller.")]
    return np.array(slave.get(*[n for n in names if n != "controller.Ts"]))


def _ints(slave):
    return list(slave.fmu.getInteger([slave.vr["fault_flag"], slave.vr["fault_count"]]))


def test_controller_fmu_validates_and_carries_the_generated_controller(alt_params, ctrl_fmu):
    assert validate_fmu(str(ctrl_fmu.path)) == []
    md = read_model_description(str(ctrl_fmu.path))
    assert md.modelExchange is None and md.coSimulation.modelIdentifier == CONTROLLER_ID
    v = {x.name: x for x in md.modelVariables}
    assert [x.name for x in md.modelVariables if x.causality == "input"] == [*Y, "fault_reset"]
    assert (v["fault_reset"].type, v["fault_reset"].start) == ("Boolean", "false")
    for name in ("i1", "i2"):
        assert (v[name].type, v[name].causality, v[name].variability) == (
            "Real",
            "output",
            "discrete",
        )
    for name in ("fault_flag", "fault_count"):
        assert (v[name].type, v[name].causality) == ("Integer", "output")
    assert float(v["controller.Ts"].start) == ctrl_fmu.ts == alt_params["Ts"]
    assert [u.variable.name for u in md.outputs] == ["i1", "i2", "fault_flag", "fault_count"]
    assert all(u.dependencies == [] for u in md.outputs)  # held: no direct feedthrough
    # sources/: the generated folder's controller, byte for byte, and the build description
    _, files = generate_files(build_sources(alt_params))
    with zipfile.ZipFile(ctrl_fmu.path) as zf:
        for name in CONTROLLER_FILES:
            assert zf.read(f"sources/{name}") == files[name].encode(), name
        bd = zf.read("sources/buildDescription.xml").decode()
    for name in (f"{CONTROLLER_ID}.c", "cabledamp_controller.c", "controller.c"):
        assert f'<SourceFile name="{name}"/>' in bd


def _trajectory(params, n):
    """Measurements of a closed-loop run, a NaN tracker sample and an infinite encoder one."""
    des = design_embedded_controller(params)
    res = simulate_embedded(params, des, n, lambda t: 1.0 + 2.0 * np.sin(2 * np.pi * 20 * t))
    y = np.column_stack([res.x_n, res.traj["phi1"], res.traj["phi2"], np.zeros(n)])
    y[120, 0] = np.nan
    y[121, 2] = np.inf
    return y


def test_one_step_of_ts_is_one_sample_of_the_generated_c(alt_params, ctrl_fmu, tmp_path):
    """300 samples: outputs, state, fault flag and count equal the C's, bit for bit."""
    n = 300
    y = _trajectory(alt_params, n)
    with zipfile.ZipFile(ctrl_fmu.path) as zf:
        (tmp_path / "controller.c").write_bytes(zf.read("sources/controller.c"))
    c_step = compiled_controller(tmp_path / "controller.c", tmp_path / "libc.so")
    ctrl = controller_function(design_embedded_controller(alt_params))
    md = read_model_description(str(ctrl_fmu.path))
    slave = SIL.Slave(ctrl_fmu.path, tmp_path / "fmu")
    Ts = ctrl_fmu.ts
    s = np.asarray(ctrl.s0, float)
    u_pre = np.asarray(ctrl.info.u_pre, float)
    assert slave.get("i1", "i2") == list(u_pre)  # before the first step: the preload
    count, flags, us = 0, [], []
    for k in range(n):
        slave.set(dict(zip(Y, y[k], strict=True)))
        slave.fmu.doStep(currentCommunicationPoint=k * Ts, communicationStepSize=Ts)
        u, s_next, fault = c_step(y[k], s)
        u_ca, s_ca, f_ca = (np.array(a).ravel() for a in ctrl.step_fault(y[k], s))
        s = s_next
        count += int(fault[0] != 0)
        got = np.array(slave.get("i1", "i2"))
        np.testing.assert_array_equal(got, u)
        np.testing.assert_array_equal(_states(slave, md), s_next)
        assert _ints(slave) == [int(fault[0]), count]
        np.testing.assert_allclose(u_ca, u, rtol=1e-12, atol=0)
        assert f_ca[0] == fault[0]
        flags.append(int(fault[0]))
        us.append(got)
    slave.close()
    us = np.array(us)
    assert flags[120] != 0 and flags[121] != 0 and count >= 2
    assert not any(flags[:120])  # the undisturbed samples are valid
    # a fault fades the currents to the preload with the feedback's share: no step
    assert np.abs(us[120] - us[119]).max() <= 0.5 and np.all(np.isfinite(us[120]))
    # recovery: valid samples again, and the feedback back in after the hold and ramp
    assert flags[-1] == 0 and np.max(np.abs(us[-20:] - u_pre)) > 1e-3


def test_steps_of_several_ts_and_a_step_that_is_not_a_multiple(ctrl_fmu, tmp_path, capsys):
    Ts = ctrl_fmu.ts
    md = read_model_description(str(ctrl_fmu.path))
    one, three = SIL.Slave(ctrl_fmu.path, tmp_path / "a"), SIL.Slave(ctrl_fmu.path, tmp_path / "b")
    start = dict(zip(Y, one.get(*Y), strict=True))
    y = {**start, "x_n": start["x_n"] + 2e-4, "phi1": start["phi1"] + 1e-3}
    for sl in (one, three):
        sl.set(start)
    for k in range(3):  # the first sample takes the operating point, then a displacement
        one.fmu.doStep(currentCommunicationPoint=k * Ts, communicationStepSize=Ts)
        one.set(y)
    one.fmu.doStep(currentCommunicationPoint=3 * Ts, communicationStepSize=Ts)
    three.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=Ts)
    three.set(y)
    # a step of 3 Ts: three samples on the held inputs, the same as three steps of Ts
    three.fmu.doStep(currentCommunicationPoint=Ts, communicationStepSize=3 * Ts)
    np.testing.assert_array_equal(one.get("i1", "i2"), three.get("i1", "i2"))
    np.testing.assert_array_equal(_states(one, md), _states(three, md))
    # 1e-9 Ts off a multiple is a multiple; 1.5 Ts is refused, with a message
    three.fmu.doStep(currentCommunicationPoint=4 * Ts, communicationStepSize=Ts * (1 + 1e-9))
    capsys.readouterr()
    with pytest.raises(FMICallException):
        three.fmu.doStep(currentCommunicationPoint=5 * Ts, communicationStepSize=1.5 * Ts)
    assert "is not a whole multiple of the controller's sample time" in capsys.readouterr().out
    one.close()
    three.close()
    # the fault flag and count, and the fault reset (a stand at rest)
    rest = SIL.Slave(ctrl_fmu.path, tmp_path / "c")
    u_pre = rest.get("i1", "i2")
    rest.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=Ts)
    rest.set({"x_n": float("nan")})
    rest.fmu.doStep(currentCommunicationPoint=Ts, communicationStepSize=Ts)
    flag, count = _ints(rest)
    # at rest a fault fades to the preload (to rounding)
    assert flag & 1 and count == 1 and rest.get("i1", "i2") == pytest.approx(u_pre, abs=1e-9)
    rest.set(start)
    rest.fmu.setBoolean([rest.vr["fault_reset"]], [True])
    rest.fmu.doStep(currentCommunicationPoint=2 * Ts, communicationStepSize=Ts)
    assert _ints(rest) == [0, 0]
    rest.fmu.setBoolean([rest.vr["fault_reset"]], [False])
    rest.set({"phi2": float("inf")})
    rest.fmu.doStep(currentCommunicationPoint=3 * Ts, communicationStepSize=Ts)
    assert _ints(rest) == [1, 1]
    rest.close()


def test_rebuilt_from_its_sources_by_fmpy_and_the_strict_flags(ctrl_fmu, tmp_path):
    y = _trajectory_short(ctrl_fmu, tmp_path)
    unzipped, binary = rebuilt_by_fmpy(ctrl_fmu.path, CONTROLLER_ID, tmp_path)
    original = _replay(ctrl_fmu.path, y, ctrl_fmu.ts, tmp_path / "o")
    rebuilt = _replay(unzipped, y, ctrl_fmu.ts, tmp_path / "r")
    np.testing.assert_array_equal(rebuilt, original)
    shutil.copyfile(build_binary(unzipped / "sources", CONTROLLER_ID, tmp_path / "s.so"), binary)
    np.testing.assert_array_equal(_replay(unzipped, y, ctrl_fmu.ts, tmp_path / "s"), original)


def _trajectory_short(ctrl_fmu, tmp_path):
    md = read_model_description(str(ctrl_fmu.path))
    y_op = np.array([float(next(v.start for v in md.modelVariables if v.name == n)) for n in Y])
    k = np.arange(60)[:, None]
    return y_op + np.array([2e-4, 1e-3, -1e-3, 0.0]) * np.sin(0.3 * k)


def _replay(fmu, y, Ts, work):
    slave = SIL.Slave(fmu, work)
    out = []
    for k in range(len(y)):
        slave.set(dict(zip(Y, y[k], strict=True)))
        slave.fmu.doStep(currentCommunicationPoint=k * Ts, communicationStepSize=Ts)
        out.append(slave.get("i1", "i2"))
    slave.close()
    return np.array(out)


def test_cli_controller_and_the_bad_combination(alt_params, ctrl_fmu, tmp_path, capsys):
    pfile = tmp_path / "p.toml"
    pfile.write_text(to_toml(alt_params))
    out, js = tmp_path / "c.fmu", tmp_path / "c.json"
    args = ["export-fmu", "--controller", "--params", str(pfile), "--out", str(out)]
    assert main([*args, "--json", str(js)]) == 0
    result = json.loads(js.read_text())
    assert result["guid"] == read_model_description(str(out)).guid == ctrl_fmu.guid
    assert result["controller"] is True and result["fmi_types"] == ["CoSimulation"]
    assert f"binaries/linux64/{CONTROLLER_ID}.so" in result["files"]
    assert {"i1", "i2", "fault_flag", "fault_count", "x_n"} <= set(result["variables"])
    assert out.read_bytes() == ctrl_fmu.path.read_bytes()
    capsys.readouterr()
    bad = tmp_path / "bad.fmu"
    assert main(["export-fmu", "--controller", "--closed-loop", "--out", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--controller" in err[0] and "--closed-loop" in err[0]
    assert not bad.exists()


def test_sil_example_reproduces_the_loops(alt_params, plant_fmu, loop_fmu, ctrl_fmu):
    """Plant FMU + controller FMU at Ts: with one sample of I/O delay (the design's) the
    closed-loop FMU and the Python loop of that delay; with none, the Python loop without."""
    fmus = {"plant": plant_fmu.path, "controller": ctrl_fmu.path, "closed_loop": loop_fmu.path}
    delayed = SIL.compare(alt_params, fmus, 0.3, io_delay=1)
    at_once = SIL.compare(alt_params, fmus, 0.3, io_delay=0)
    assert delayed["response"]["x_n_range"] > 1e-6 and delayed["response"]["faults"] == 0
    for d in (delayed["python_loop"], delayed["closed_loop_fmu"], at_once["python_loop"]):
        assert d["x_n_rel"] < 1e-9 and d["i1"] < 1e-9 and d["i2"] < 1e-9, d
    # the sample of delay matters: the closed-loop FMU has the design's
    assert at_once["closed_loop_fmu"]["x_n_rel"] > 1e-3


def test_a_prefixed_controller_fmu_gives_the_same_currents(alt_params, ctrl_fmu, tmp_path):
    """export-fmu --controller --prefix axis_y: the axis_y folder's C inside, the model
    identifier axis_y_embedded_controller, the currents of the default FMU bit for bit."""
    out = tmp_path / "axis_y.fmu"
    pfile = tmp_path / "p.toml"
    pfile.write_text(to_toml(alt_params))
    args = ["export-fmu", "--controller", "--prefix", "axis_y", "--params", str(pfile)]
    assert main([*args, "--out", str(out)]) == 0
    assert validate_fmu(str(out)) == []
    md = read_model_description(str(out))
    assert md.coSimulation.modelIdentifier == "axis_y_embedded_controller"
    _, files = generate_files(build_sources(alt_params, Options(prefix="axis_y")))
    with zipfile.ZipFile(out) as zf:
        for name in CONTROLLER_FILES:
            assert zf.read(f"sources/{name}") == files[name].encode(), name
        assert "binaries/linux64/axis_y_embedded_controller.so" in zf.namelist()
    y = _trajectory_short(ctrl_fmu, tmp_path)
    Ts = float(alt_params["Ts"])
    mine = _replay(out, y, Ts, tmp_path / "a")
    assert np.array_equal(mine, _replay(ctrl_fmu.path, y, Ts, tmp_path / "b"))
    assert main(["export-fmu", "--prefix", "axis_y", "--out", str(tmp_path / "p.fmu")]) == 2
