"""FMI 2.0 export with switches: event indicators at the arguments of sign and max, Model
Exchange through friction stick-slip and cable slack against RK4 (tolerances as in test_fmu.py)."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu
from fmu_support import (
    CS_TOL,
    ME_TOL,
    PLANT_INPUTS,
    T_PLANT,
    H,
    at_grid,
    held_reference,
    model_exchange,
    plant_signals,
    rel_err,
    table,
)

from cabledamp.codegen.fmu import (
    export_fmu,
    wrapper_source,
)
from cabledamp.derivation import symbols as sym
from cabledamp.derivation.effects import build_model
from cabledamp.derivation.parameters import validate
from cabledamp.derivation.switches import model_switches
from cabledamp.numerics.casadi_functions import plant_ode, quantities
from cabledamp.numerics.simulate import Trajectory, cable_forces, equilibrium
from cabledamp.numerics.switching import switch_functions

# ---------------------------------------------------------------------------- event indicators

FRICTION = {"tau_c1": 0.01, "tau_c2": 0.012}  # N m: ~0.07 A of drive current each
FRICTION_TOL = 5e-3


@pytest.fixture(scope="module")
def friction_params(alt_params):
    return validate({**alt_params, **FRICTION}, "friction")


@pytest.fixture(scope="module")
def friction_fmu(friction_params, tmp_path_factory):
    return export_fmu(friction_params, tmp_path_factory.mktemp("friction") / "friction.fmu")


def reversing_sweep(t):
    """Drive currents that reverse both drives several times, and a tip force."""
    u = np.column_stack([0.3 * np.sin(2 * np.pi * 4 * t), -0.3 * np.sin(2 * np.pi * 4 * t + 1.0)])
    d = np.zeros((len(t), 3))
    d[:, 2] = 0.3 * np.sin(2 * np.pi * 9 * t)
    return u, d


def test_event_indicators_are_the_arguments_of_sign_and_max(alt_params):
    """phid1, phid2 for coulomb_friction, the unclipped cable forces for cable_slack."""
    assert model_switches(build_model(alt_params)) == []
    p = validate({**alt_params, **FRICTION, "cable_slack": 1.0}, "both")
    model = build_model(p)
    switches = model_switches(model)
    assert [sw.name for sw in switches] == ["F_1", "F_2", "phid1", "phid2"]
    names = [str(z) for z in model.states]
    assert [sw.state for sw in switches] == [-1, -1, names.index("phid1"), names.index("phid2")]
    ode_m, sw_fn = switch_functions(model, switches, "t")
    x = np.array([1e-3, 0.02, -0.03, 0.05, 2.0, -1.5])
    uu, dd = np.array([0.4, -0.7]), np.array([1e-4, 2e-3, 0.2])
    pv = [float(p[str(z)]) for z in model.params]
    unclipped = build_model({**p, "cable_slack": 0.0})  # the same forces without the Max
    F = np.array(quantities(unclipped, [sym.F1, sym.F2], "F")(x, uu, dd, pv)).ravel()
    modes = [1.0 if F[0] > 0 else 0.0, 1.0 if F[1] > 0 else 0.0, 1.0, -1.0]
    g, a, b = (np.array(v).ravel() for v in sw_fn(x, uu, dd, pv, modes))
    np.testing.assert_allclose(g, [F[0], F[1], x[4], x[5]], rtol=1e-12)
    # gdot = a + b sign(phid_i) = phidd_i: b = -tau_ci / I_i
    np.testing.assert_allclose(b[2:], [-p["tau_c1"] / p["I_1"], -p["tau_c2"] / p["I_2"]])
    # slipping, with the modes the signs and maxes have here: the model's own ODE
    ref = np.array(plant_ode(model)(x, uu, dd, pv)).ravel()
    np.testing.assert_allclose(np.array(ode_m(x, uu, dd, pv, modes)).ravel(), ref, rtol=1e-12)
    # drive 1 at rest, pushed by a torque the friction can hold: stuck (mode 0), phidd1 = 0,
    # where sign(0) = 0 in the model's ODE accelerates it
    u0 = np.array([0.5, -0.5])
    xs = equilibrium(model, p, u0)  # at rest, both cables taut
    weak = u0 + [0.5 * p["tau_c1"] / p["k_t1"], 0.0]  # half the torque the friction holds
    stick = [1.0, 1.0, 0.0, 1.0]
    _, a1, b1 = (np.array(v).ravel() for v in sw_fn(xs, weak, dd, pv, stick))
    assert abs(a1[2]) < -b1[2]
    acc = np.array(ode_m(xs, weak, dd, pv, stick)).ravel()
    free = np.array(plant_ode(model)(xs, weak, dd, pv)).ravel()
    assert abs(a1[2]) == pytest.approx(-0.5 * b1[2], rel=1e-6)
    assert abs(free[4]) == pytest.approx(abs(a1[2]), rel=1e-6)
    assert abs(acc[4]) < 1e-12 * abs(a1[2])
    np.testing.assert_allclose(np.delete(acc, [4, 5]), np.delete(free, [4, 5]), rtol=1e-12)


@pytest.mark.slow
def test_model_exchange_with_coulomb_friction_matches_rk4(friction_params, friction_fmu):
    """A sweep that reverses the drives: CVode with the stick/slip modes completes and agrees
    with `simulate` (RK4 with sign(phid)).

    The reference is the coarse side: at h = 1e-4 s its sign(phid) chatters around standstill
    with an amplitude ~ h tau_c/I (~1.3e-3 rad/s, 3e-3 of the velocity peak) and places each
    stick/slip transition only to within a step, a first-order error in h, where the ME result
    sticks exactly (phid = 0) and locates each transition by its event indicator.  Measured:
    1.1e-3 of the peak at h = 1e-4 s, 5e-4 at h/2 (it halves: the error is the reference's);
    bound 5e-3.  Leaving the friction out changes the response by > 0.1 of the peak.
    """
    md = read_model_description(str(friction_fmu.path))
    assert md.numberOfEventIndicators == 2
    assert validate_fmu(str(friction_fmu.path)) == []
    t = np.arange(0.0, T_PLANT + H / 2, H)
    u, d = reversing_sweep(t)
    tab = table(t, [*u.T, *d.T], PLANT_INPUTS, steps=True)
    me = model_exchange(
        friction_fmu.path,
        stop_time=T_PLANT,
        input=tab,
        output_interval=H,
        output=["x_n", "phi1", "phi2", "phid1", "phid2"],
        record_events=True,
    )
    # one row per output point, one per input event, and a bounded number of state events
    n_state_events = len(me) - 2 * len(t) + 2
    assert 8 <= n_state_events <= 200
    ref = held_reference(friction_params, t, u, d, np.zeros(6))  # the CS step's RK4
    fine = held_reference(friction_params, t, u, d, np.zeros(6), substeps=80)
    frictionless = held_reference(
        {k: v for k, v in friction_params.items() if k not in FRICTION}, t, u, d, np.zeros(6)
    )
    cols = {"x_n": 0, "phi1": 1, "phi2": 2, "phid1": 4, "phid2": 5}
    for name, j in cols.items():
        got = at_grid(me, t, name)
        scale = np.max(np.abs(ref[:, j]))
        err = rel_err(got, fine[:, j], scale)
        assert err < FRICTION_TOL, (name, err)
        # the RK4 reference chatters while a drive sticks; refined (10 -> 80 sub-steps) it comes
        # closer to the located events: the remaining error is the reference's
        assert err < 0.7 * rel_err(got, ref[:, j], scale), name
        if j < 3:
            assert rel_err(frictionless[:, j], ref[:, j], scale) > 0.1  # the friction matters
    # the drives stand still over part of the sweep (stick mode: phid set to 0 on sticking,
    # held there to rounding, < 1e-12 rad/s; the reference chatters at ~1e-3 rad/s)
    for name in ("phid1", "phid2"):
        assert 0.05 < np.mean(np.abs(at_grid(me, t, name)) < 1e-12) < 0.5
    # Co-Simulation keeps integrating sign(phid) as it is: the same RK4 as the reference
    cs = simulate_fmu(
        str(friction_fmu.path),
        fmi_type="CoSimulation",
        stop_time=T_PLANT,
        input=table(t, [*u.T, *d.T], PLANT_INPUTS),
        output_interval=H,
        output=["x_n"],
    )
    assert rel_err(cs["x_n"], ref[:, 0], np.max(np.abs(ref[:, 0]))) < CS_TOL


@pytest.mark.slow
def test_model_exchange_locates_cable_slack(alt_params, tmp_path):
    """cable_slack: indicators F_1, F_2 unclipped; cables slacken and retension repeatedly."""
    p = validate({**alt_params, "cable_slack": 1.0}, "slack")
    fmu = export_fmu(p, tmp_path / "slack.fmu")
    assert read_model_description(str(fmu.path)).numberOfEventIndicators == 2
    t = np.arange(0.0, T_PLANT + H / 2, H)
    u = np.column_stack(
        [0.5 + 0.7 * np.sin(2 * np.pi * 4 * t), -0.5 - 0.7 * np.sin(2 * np.pi * 5 * t + 1.0)]
    )
    d = np.zeros((len(t), 3))
    model = build_model(p)
    x0 = equilibrium(model, p, u[0])
    ref = held_reference(p, t, u, d, x0)
    F = cable_forces(p, Trajectory(t, ref, tuple(str(z) for z in model.states)), model)
    assert 0.1 < np.mean(F[:, 0] <= 0.0) < 0.9 and 0.1 < np.mean(F[:, 1] <= 0.0) < 0.9
    me = model_exchange(
        fmu.path,
        stop_time=T_PLANT,
        input=table(t, [*u.T, *d.T], PLANT_INPUTS, steps=True),
        output_interval=H,
        start_values={n: float(x0[j]) for j, n in enumerate(("x_n", "phi1", "phi2"))},
        output=["x_n", "phi1", "phi2", "F_1", "F_2"],
        record_events=True,
    )
    assert len(me) - 2 * len(t) + 2 >= 4  # state events at the kinks
    # the kink is continuous (F = 0 on both sides): RK4 loses little there; measured 7e-7
    for j, name in enumerate(("x_n", "phi1", "phi2")):
        assert rel_err(at_grid(me, t, name), ref[:, j], np.max(np.abs(ref[:, j]))) < ME_TOL
    for j, name in enumerate(("F_1", "F_2")):
        assert rel_err(at_grid(me, t, name), F[:, j], np.max(np.abs(F[:, j]))) < 10 * ME_TOL


@pytest.mark.slow
def test_closed_loop_with_friction_at_rest_runs_in_model_exchange(friction_params, tmp_path):
    """The case that stalled without event indicators (CVode mxstep): preloaded loop at rest.

    Both drives start stuck (phid = 0 to rounding).  Nothing is asserted after 20 ms: with the
    drives locked the embedded controller runs on a constant measurement, and on its own it is
    unstable (x100 in 5 samples), so rounding-level seeds wind it up to a breakaway and a
    stick-slip cycle; the RK4 reference with sign(phid) instead creeps (its chattering acts as
    a damper ~ I/h) and stays at rest.  See the README's limits.
    """
    fmu = export_fmu(friction_params, tmp_path / "loop.fmu", closed_loop=True)
    md = read_model_description(str(fmu.path))
    assert md.numberOfEventIndicators == 2
    assert validate_fmu(str(fmu.path)) == []
    res = model_exchange(
        fmu.path,
        stop_time=0.3,
        output_interval=fmu.ts,
        output=["phid1", "phid2", "i1"],
    )
    assert res["time"][-1] == pytest.approx(0.3)
    early = res["time"] <= 0.02
    for name in ("phid1", "phid2"):
        assert np.max(np.abs(res[name][early])) < 1e-12
    assert np.max(np.abs(res["i1"][early] - res["i1"][0])) < 1e-6


def test_models_without_sign_or_max_have_no_event_indicators(plant_fmu, loop_fmu):
    for fmu in (plant_fmu, loop_fmu):
        with zipfile.ZipFile(fmu.path) as zf:
            md = zf.read("modelDescription.xml").decode()
            config = zf.read("sources/cabledamp_fmu_config.h").decode()
        assert 'numberOfEventIndicators="0"' in md
        assert "CD_NZ" not in config and "cd_switch" not in config


def test_the_recorded_x_n_is_an_output(alt_params, tmp_path):
    """Terms of the x_n measurement in the parameter file: tunable parameters, and the output
    x_n_recorded is c0 + (1 + c1) x_n + c2 x_n^2 of the FMU's own x_n (Co-Simulation)."""
    terms = {
        "term_measurement__offset": 3e-4,
        "term_measurement__x_n": 0.06,
        "term_measurement__pow2_x_n": -40.0,
    }
    p = validate({**alt_params, **terms})
    fmu = export_fmu(p, tmp_path / "tracker.fmu")
    assert validate_fmu(str(fmu.path)) == []
    md = read_model_description(str(fmu.path))
    v = {x.name: x for x in md.modelVariables}
    assert (v["x_n_recorded"].causality, v["x_n_recorded"].unit) == ("output", "m")
    for key, value in terms.items():
        assert (v[key].causality, v[key].variability) == ("parameter", "tunable")
        assert float(v[key].start) == value
    assert v["term_measurement__pow2_x_n"].unit == "m^-1"
    t = np.arange(0.0, 0.1 + H / 2, H)
    u, d = plant_signals(t)
    cs = simulate_fmu(
        str(fmu.path),
        fmi_type="CoSimulation",
        stop_time=0.1,
        input=table(t, [*u.T, *d.T], PLANT_INPUTS),
        output_interval=H,
        output=["x_n", "x_n_recorded"],
    )
    x = np.asarray(cs["x_n"])
    expected = 3e-4 + 1.06 * x - 40.0 * x**2
    assert np.max(np.abs(cs["x_n_recorded"] - expected)) < 1e-12
    assert np.max(np.abs(cs["x_n_recorded"] - x)) > 1e-4


def test_the_wrapper_is_one_file_for_every_model_and_its_configuration_differs(
    plant_fmu, loop_fmu, friction_fmu
):
    """The FMI functions are the same C for plant, loop and event indicators; the model is in
    the rendered configuration header."""
    wrappers, configs = set(), set()
    for fmu in (plant_fmu, loop_fmu, friction_fmu):
        with zipfile.ZipFile(fmu.path) as zf:
            wrappers.add(zf.read(f"sources/{fmu.model_identifier}.c"))
            configs.add(zf.read("sources/cabledamp_fmu_config.h"))
    assert wrappers == {wrapper_source()}
    assert b"{{" not in wrapper_source() and b"{%" not in wrapper_source()
    assert len(configs) == 3
    with zipfile.ZipFile(friction_fmu.path) as zf:
        config = zf.read("sources/cabledamp_fmu_config.h").decode()
    assert "#define CD_NZ 2" in config and "#define CD_CLOSED_LOOP" not in config
    with zipfile.ZipFile(loop_fmu.path) as zf:
        config = zf.read("sources/cabledamp_fmu_config.h").decode()
    assert "#define CD_CLOSED_LOOP 1" in config and "#define CD_NZ" not in config
