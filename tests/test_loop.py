"""Typed linear models, the sampled loop, its response to a continuous sinusoid, the Kalman gain."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from cabledamp.control import design as cd
from cabledamp.control import embedded as em
from cabledamp.control import frequency as fr
from cabledamp.control import loop as lp
from cabledamp.control import robustness as rb
from cabledamp.control.models import LinearModel


def test_disturbance_columns_are_taken_by_name(params):
    """The tip force acts on the beam alone (1/m on xd_n, Eq. (1)), the cart velocity through
    the beam damping (b/m); the position model keeps w's column, E = [B_x, B_w] of (31)."""
    tor = cd.torque_mode(params)
    r = tor.states.index("xd_n")
    expected_w = np.zeros(len(tor.states))
    expected_w[r] = 1.0 / params["m"]
    np.testing.assert_allclose(tor.E_w, expected_w, rtol=1e-12, atol=0.0)
    assert tor.disturbance("xd")[r] == pytest.approx(params["b"] / params["m"], rel=1e-12)
    np.testing.assert_array_equal(tor.disturbance_columns("w", "x")[:, 0], tor.E_w)
    pos = cd.position_mode(tor)
    assert pos.disturbances == ("x", "w") and pos.states == ("x_n", "q")
    np.testing.assert_allclose(pos.E_w, [0.0, 1.0 / params["m"]], rtol=1e-12)
    assert pos.disturbance("x")[0] == pos.D_x == tor.disturbance("xd")[r]
    with pytest.raises(KeyError, match="no disturbance 'xd'"):
        pos.disturbance("xd")


def test_a_model_checks_its_shapes_against_its_names(params):
    tor = cd.torque_mode(params)
    with pytest.raises(ValueError, match="E has shape"):
        LinearModel(
            tor.A,
            tor.B,
            tor.E,
            tor.C,
            states=tor.states,
            inputs=tor.inputs,
            disturbances=("x", "w"),
            outputs=tor.outputs,
        )
    sys = tor.statespace(with_disturbances=True)
    assert sys.input_labels == ["i1", "i2", "x", "xd", "w"] and sys.output_labels == ["x_n"]
    f = 5.0
    np.testing.assert_allclose(
        sys(2j * np.pi * f)[0, 4], fr.frf(tor.A, tor.E_w, tor.C, f)[0], rtol=1e-12
    )


def _simulated_response(ctrl: em.EmbeddedController, f_hz: float, seconds: float) -> complex:
    """x_n/w of the loop from a time simulation: the continuous plant under w = cos(wt) (an
    oscillator in the state, sampled exactly with expm) with the currents held over each
    sample, the commands delayed by n_delay samples, the controller run on the samples."""
    plant = ctrl.linear.plant.model
    n = len(plant.states)
    w = 2 * np.pi * f_hz
    F = np.zeros((n + 4, n + 4))
    F[:n, :n], F[:n, n], F[:n, n + 2 :] = plant.A, plant.E_w, plant.B
    F[n, n + 1], F[n + 1, n] = -w, w  # c' = -w s, s' = w c: c = cos(wt)
    Phi = sla.expm(F * ctrl.Ts)
    contr = lp.controller_system(ctrl)
    meas = [plant.states.index(q) for q in em.MEASURED]
    xi = np.zeros(n + 4)
    xi[n] = 1.0
    xc = np.zeros(contr.nstates)
    way = [np.zeros(2)] * ctrl.n_delay
    steps = int(round(seconds / ctrl.Ts))
    t, x_n = np.arange(steps) * ctrl.Ts, np.empty(steps)
    for k in range(steps):
        y = xi[meas]
        x_n[k] = xi[plant.states.index("x_n")]
        u = contr.C @ xc + contr.D @ y
        xc = contr.A @ xc + contr.B @ y
        way.append(u)
        xi[n + 2 :] = way.pop(0)
        xi = Phi @ xi
    keep = t >= seconds / 2  # the transient has decayed
    G = np.column_stack([np.cos(w * t[keep]), np.sin(w * t[keep])])
    a, b = np.linalg.lstsq(G, x_n[keep], rcond=None)[0]
    return complex(a, -b)


@pytest.mark.parametrize(
    "extra", [{}, {"T_a1": 1e-3, "T_a2": 2e-3, "n_delay": 2.0}], ids=["default", "lag+delay2"]
)
@pytest.mark.slow
def test_sampled_loop_frf_against_a_time_simulation(params, extra):
    """The sinusoid-input response agrees with the simulated steady state at the samples,
    and differs from the held-w loop by far more than the tolerance."""
    ctrl = em.design_embedded_controller({**params, **extra})
    loop = lp.linear_loop(ctrl)
    rho = np.max(np.abs(np.linalg.eigvals(loop.system.A)))
    seconds = 2 * np.log(1e-15) / np.log(rho) * ctrl.Ts
    f = np.array([2.0, fr.beam_resonance_hz(params), 40.0, 230.0])
    H = fr.sampled_loop_frf(ctrl, f)
    held = loop.system(np.exp(2j * np.pi * f * ctrl.Ts))
    for fk, Hk, Hh in zip(f, H, held, strict=True):
        sim = _simulated_response(ctrl, fk, max(seconds, 1.0))
        assert abs(sim - Hk) <= 1e-11 * abs(Hk)
        assert abs(Hh - Hk) > 1e-4 * abs(Hk)


def test_linear_check_of_the_nominal_stand_is_the_design_loop(params):
    """The unperturbed case closes the controller around the design plant itself."""
    ctrl = em.design_embedded_controller(params)
    zero = (0.0, 0.0)
    case = rb.Case("nominal", 0, 0.0, zero, 0.0, zero, zero)
    loop = rb.perturbed_loop(ctrl, case.stand(params), 0)
    own = lp.linear_loop(ctrl)
    np.testing.assert_allclose(loop.system.A, own.system.A, rtol=0, atol=1e-12)
    out = rb.linear_check(ctrl, params, case)
    assert out["rho"] == pytest.approx(np.max(np.abs(np.linalg.eigvals(own.system.A))))
    red = fr.reduction(params, lambda ff: fr.sampled_loop_frf(ctrl, ff), rb.BAND)
    assert out["worst_band_db"] == pytest.approx(red["worst_db"], abs=1e-9)
    stiffer = rb.linear_check(ctrl, params, rb.Case("lag, k_L", 0, 2e-3, zero, 0.2, zero, zero))
    assert abs(stiffer["at_resonance_db"] - out["at_resonance_db"]) > 0.1
    late = rb.linear_check(ctrl, params, rb.Case("d+8", 8, 0.0, zero, 0.0, zero, zero))
    assert late["rho"] > 1.0 and "at_resonance_db" not in late


def test_kalman_prior_solves_the_riccati_equation(params):
    """P = A (P - P C^T (C P C^T + R)^-1 C P) A^T + Q and M = P C^T (C P C^T + R)^-1, on a stand
    (current-loop lag, stronger drives) where python-control's dlqe refuses G Q G^T."""
    p = {**params, "T_a1": 1e-3, "T_a2": 2e-3, "k_t1": 3 * params["k_t1"]}
    p["k_t2"] = 3 * params["k_t2"]
    ctrl = em.design_embedded_controller(p)
    obs, M, P = ctrl.linear.observer, ctrl.linear.M, ctrl.linear.P
    noise = ctrl.info.noise
    G = np.hstack([obs.B, np.eye(len(obs.states))[:, [obs.states.index("w")]]])
    Q = G @ np.diag([noise["sigma_i"] ** 2] * 2 + [noise["sigma_dw"] ** 2]) @ G.T
    R = np.diag([noise["sigma_xn"] ** 2, noise["sigma_phi1"] ** 2, noise["sigma_phi2"] ** 2])
    S = obs.C @ P @ obs.C.T + R
    np.testing.assert_allclose(M @ S, P @ obs.C.T, rtol=1e-9, atol=1e-12 * np.abs(P).max())
    post = P - P @ obs.C.T @ np.linalg.solve(S, obs.C @ P)
    resid = obs.A @ post @ obs.A.T + Q - P
    assert np.abs(resid).max() <= 1e-9 * np.abs(P).max()
    assert np.max(np.abs(np.linalg.eigvals(obs.A @ (np.eye(len(obs.states)) - M @ obs.C)))) < 1


def test_typed_design_matches_what_info_states(params):
    """The JSON-facing info holds the same operating point, names and gains as the fields."""
    ctrl = em.design_embedded_controller(params)
    info = ctrl.info
    assert tuple(info.s_names) == ctrl.s_names and list(info.s_op) == list(ctrl.s_op)
    assert info.n_delay == ctrl.n_delay and info.u_pre == ctrl.u_pre.tolist()
    assert info.y_op == ctrl.linear.y_op.tolist()
    np.testing.assert_array_equal(info.K_d, ctrl.linear.K_d)
    Kz, Ku = ctrl.linear.K_z, ctrl.linear.K_u
    assert Kz.shape == (2, 6) and Ku.shape == (2, 2 * ctrl.n_delay)
    plant = lp.delayed_plant(ctrl)
    assert plant.states[6:] == ("i1_way1", "i2_way1") and plant.outputs == em.MEASURED


def test_the_embedded_controller_sees_the_recorded_x_n() -> None:
    """The controller measures x_n through the parameter file's output map: a tracker offset
    enters exactly where a constant measurement error does; a gain error under a tip force
    changes the currents."""
    from cabledamp.control.closed_loop import simulate_embedded
    from cabledamp.control.embedded import design_embedded_controller
    from cabledamp.derivation.parameters import load_params

    params = load_params()
    ctrl = design_embedded_controller(params)
    n = 300
    offset = {**params, "term_measurement__offset": 2e-4}
    noise = np.zeros((n, 3))
    noise[:, 0] = 2e-4
    a = simulate_embedded(offset, ctrl, n, lambda t: 0.0 * t)
    b = simulate_embedded(params, ctrl, n, lambda t: 0.0 * t, meas_noise=noise)
    assert np.array_equal(a.u, b.u)
    gain = {**params, "term_measurement__x_n": 0.5}
    push = simulate_embedded(gain, ctrl, n, lambda t: 1.0 + 0.0 * t)
    plain = simulate_embedded(params, ctrl, n, lambda t: 1.0 + 0.0 * t)
    assert np.max(np.abs(push.u - plain.u)) > 1e-2
