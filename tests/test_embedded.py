"""The embedded controller: its model value, its limits, and its loop on the nonlinear plant."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from cabledamp.control import closed_loop as cl
from cabledamp.control import design as cd
from cabledamp.control.embedded import EmbeddedController, design_embedded_controller
from cabledamp.control.loop import linear_loop
from cabledamp.core.errors import InputError
from cabledamp.numerics.controller_functions import controller_function


@pytest.fixture(scope="module")
def ctrl_default():
    from cabledamp.derivation.parameters import load_params

    return design_embedded_controller(load_params())


def _eval(ctrl: EmbeddedController, y, s):
    subs = dict(zip(ctrl.y, y, strict=True)) | dict(zip(ctrl.s, s, strict=True))
    u = np.array([float(e.xreplace(subs)) for e in ctrl.u])
    sn = np.array([float(e.xreplace(subs)) for e in ctrl.s_next])
    return u, sn


def test_model_value_shape(ctrl_default):
    c = ctrl_default
    assert c.Ts == pytest.approx(1e-3)
    assert len(c.y) == 4 and len(c.u) == 2
    assert len(c.s) == len(c.s_next) == len(c.s0)
    allowed = set(c.y) | set(c.s)
    for e in c.u + c.s_next:
        assert e.free_symbols <= allowed
    assert all(e.has(sp.Min) and e.has(sp.Max) for e in c.u)


def test_rest_is_a_fixed_point(ctrl_default):
    c = ctrl_default
    u, sn = _eval(c, c.info.y_op, c.s0)
    assert np.allclose(u, c.info.u_pre, rtol=1e-9, atol=1e-9)
    started = c.info.s_names.index("started")
    assert sn[started] == 1.0  # the first valid sample starts the controller
    # the first sample sets every reading's reference: the unchanged-sample counts start at
    # zero, every other state stays put
    counts = [c.info.s_names.index(q) for q in ("same1", "same2", "same_x_n")]
    assert [sn[i] for i in counts] == [0.0, 0.0, 0.0]
    keep = [started, *counts]
    assert np.allclose(np.delete(sn, keep), np.delete(c.s0, keep), atol=1e-9)
    u2, sn2 = _eval(c, c.info.y_op, sn)
    assert np.allclose(u2, c.info.u_pre, atol=1e-9)
    assert np.allclose(np.delete(sn2, counts), np.delete(sn, counts), atol=1e-9)


def test_start_up_on_a_stand_resting_elsewhere(ctrl_default):
    """The stand rests elsewhere (another cable stretch, tension imbalance): no step at the
    start, the first sample is taken as the operating point."""
    c = ctrl_default
    y = np.array(c.info.y_op) + np.array([5e-4, 8e-3, -6e-3, 0.0])
    u, sn = _eval(c, y, c.s0)
    assert np.allclose(u, c.info.u_pre, atol=1e-9)
    names = c.info.s_names
    assert sn[names.index("phi1_ref")] == pytest.approx(8e-3)
    assert sn[names.index("x_n_ref")] == pytest.approx(5e-4)
    u2, _ = _eval(c, y, sn)
    assert np.allclose(u2, c.info.u_pre, atol=1e-9)
    # the same angles once started are a real deviation: the feedback acts
    s_started = np.array(c.s0)
    s_started[names.index("started")] = 1.0
    u3, _ = _eval(c, y, s_started)
    assert np.abs(u3 - c.info.u_pre).max() > 0.1
    # preload: both cables at F_pre through the drive torques
    p_i1, p_i2 = c.info.u_pre
    assert p_i1 > 0 > p_i2


def test_limits_floor_and_saturation(ctrl_default, params):
    c = ctrl_default
    y_op = np.array(c.info.y_op)
    lim = c.limits
    s_run = np.array(c.s0)  # a running controller (started at the operating point)
    s_run[c.info.s_names.index("started")] = 1.0
    for dx in (2e-3, -2e-3, 1e-3, -1e-3):
        y = y_op + np.array([dx, 0, 0, 0])
        u, _ = _eval(c, y, s_run)
        tension1 = params["k_t1"] * u[0] / params["r_1"]
        tension2 = -params["k_t2"] * u[1] / params["r_2"]
        assert tension1 >= lim["F_min"] - 1e-9 and tension2 >= lim["F_min"] - 1e-9
        assert np.all(np.abs(u) <= lim["i_max"] + 1e-12)
    u_big, _ = _eval(c, y_op + np.array([-2e-3, 0, 0, 0]), s_run)
    u_small, _ = _eval(c, y_op + np.array([2e-3, 0, 0, 0]), s_run)
    # one of the two pushes hits a limit on each drive
    assert {round(u_big[0], 9), round(u_small[0], 9)} & {
        round(lim["i_max"], 9),
        round(lim["i1_floor"], 9),
    }


def test_casadi_translation_matches_sympy(ctrl_default):
    c = ctrl_default
    f = controller_function(c).step
    rng = np.random.default_rng(3)
    y = np.array(c.info.y_op) + rng.normal(scale=[1e-4, 1e-3, 1e-3, 1e-4])
    s = rng.normal(scale=1e-4, size=len(c.s))
    u_ref, s_ref = _eval(c, y, s)
    u, sn = f(y, s)
    assert np.allclose(np.array(u).ravel(), u_ref, rtol=1e-12, atol=1e-12)
    assert np.allclose(np.array(sn).ravel(), s_ref, rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("nd", [0, 1, 2])
@pytest.mark.slow
def test_discrete_poles_placed_with_delay(params, nd):
    """The paper's design, delay compensated: poles exp(s Ts), the delay's poles at 0."""
    c = design_embedded_controller(dict(params, n_delay=nd), design="experiment")
    info = c.info
    wanted = np.concatenate([np.exp(np.asarray(info.poles_s_wanted) * c.Ts), np.zeros(2 * nd)])
    poles = np.asarray(info.poles_z)
    assert len(poles) == 6 + 2 * nd
    big = poles[np.abs(poles) > 1e-3]
    assert cd.match_error(big, wanted[np.abs(wanted) > 0]) < 1e-6
    assert np.sum(np.abs(poles) <= 1e-3) == 2 * nd
    assert np.max(np.abs(info.observer_poles_z)) < 1.0
    assert np.max(np.abs(np.linalg.eigvals(linear_loop(c).system.A))) < 1.0


@pytest.mark.slow
def test_default_design_is_lqg_for_the_delayed_loop(ctrl_default):
    """The default: LQR of the delay-augmented model; the loop stays stable with one more
    sample of delay, where the delay-free design with a fast observer does not."""
    info = ctrl_default.info
    assert info.design == "lqg" and info.n_delay == 1
    assert np.max(np.abs(info.poles_z)) < 1.0
    assert np.max(np.abs(np.linalg.eigvals(linear_loop(ctrl_default, 1).system.A))) < 1.0
    from cabledamp.derivation.parameters import load_params

    old = design_embedded_controller(
        dict(load_params(), n_delay=0),
        design="experiment",
        noise={"sigma_i": 0.05, "sigma_xn": 1e-5, "sigma_phi1": 1e-5, "sigma_phi2": 1e-5},
    )
    assert np.max(np.abs(np.linalg.eigvals(linear_loop(old, 1).system.A))) > 1.0


def test_current_loop_lag_in_the_design_model(params):
    c = design_embedded_controller(dict(params, T_a1=1e-3, T_a2=2e-3))
    assert c.info.lag and c.info.states[-2:] == ("M_1lag", "M_2lag")
    assert c.linear.sampled.A.shape == (8, 8)
    assert "zhat_M_1lag" in c.info.s_names
    assert np.max(np.abs(np.linalg.eigvals(linear_loop(c).system.A))) < 1.0


def test_bad_delay_is_an_input_error(params):
    with pytest.raises(InputError):
        design_embedded_controller(dict(params, n_delay=1.5))


def test_bad_limits_are_input_errors(params):
    p = dict(params, F_min=200.0)
    with pytest.raises(InputError):
        design_embedded_controller(p)
    p = dict(params, F_pre=100.0)
    with pytest.raises(InputError):
        design_embedded_controller(p)


def _resonance_reduction_db(p, ctrl):
    fb = np.sqrt(p["k"] / p["m"]) / (2 * np.pi)
    s = 2j * np.pi * fb
    beam = abs(1.0 / (p["m"] * s * s + p["b"] * s + p["k"]))
    n = int(round(1.2 / ctrl.Ts))
    res = cl.simulate_embedded(p, ctrl, n, lambda t: np.sin(2 * np.pi * fb * t), substeps=4)
    amp = abs(cl.sine_response(res.t, res.x_n, fb, 0.6))
    return 20 * np.log10(amp / beam), res


@pytest.mark.parametrize("which", ["default", "other"])
@pytest.mark.slow
def test_nonlinear_loop_stable_and_20db(which, params, other_params):
    p = params if which == "default" else other_params
    ctrl = design_embedded_controller(p)
    red, res = _resonance_reduction_db(p, ctrl)
    assert red <= -20.0
    assert np.all(np.isfinite(res.traj.states))
    # cables stay taut, currents inside the drive limits
    assert res.forces.min() > 0.0
    assert np.abs(res.u).max() <= ctrl.info.i_max + 1e-12
    # stability: after an impulse-like force the stand returns to its operating point
    n = int(round(0.6 / ctrl.Ts))
    res2 = cl.simulate_embedded(p, ctrl, n, lambda t: np.where(t < 0.01, 5.0, 0.0), substeps=2)
    dev = np.abs(res2.x_n - ctrl.info.x_op[0])
    assert dev[-50:].max() < 1e-3 * dev.max()


@pytest.mark.slow
def test_embedded_close_to_continuous(params):
    """At the beam's resonance the 1 kHz loop is within 2 dB of the ideal continuous one."""
    ctrl = design_embedded_controller(dict(params, n_delay=0), design="experiment")
    red, _ = _resonance_reduction_db(params, ctrl)
    des = cd.design(params, "experiment")
    fb = np.sqrt(params["k"] / params["m"]) / (2 * np.pi)
    res = cl.simulate_state_feedback(
        params, des, 1200, 1e-3, lambda t: np.sin(2 * np.pi * fb * t), substeps=4
    )
    s = 2j * np.pi * fb
    beam = abs(1.0 / (params["m"] * s * s + params["b"] * s + params["k"]))
    red_c = 20 * np.log10(abs(cl.sine_response(res.t, res.x_n, fb, 0.6)) / beam)
    assert abs(red - red_c) < 2.0


def test_running_state_linearizes_to_the_linear_controller(ctrl_default):
    """About info.s_op (started, at the operating point) the CasADi step's Jacobians are
    the linear controller of `controller_system` (s0 is the not-yet-started state)."""
    import casadi as ca

    from cabledamp.control.embedded import S_NAMES
    from cabledamp.control.loop import controller_system

    c = ctrl_default
    assert tuple(c.info.s_names) == S_NAMES
    f = controller_function(c).step
    y, s = ca.SX.sym("y", 4), ca.SX.sym("s", len(c.s))
    u, _ = f(y, s)
    Du = np.array(ca.Function("j", [y, s], [ca.jacobian(u, y)])(c.info.y_op, c.info.s_op))
    K = controller_system(c)
    assert np.allclose(Du[:, :3], K.D, rtol=1e-9, atol=1e-9 * np.abs(K.D).max())
