"""Margins against an independent computation, fault handling in Python, box corners."""

from __future__ import annotations

import numpy as np
import pytest

from cabledamp.control import closed_loop as cl
from cabledamp.control import design as cd
from cabledamp.control import embedded as em
from cabledamp.control import loop as lp
from cabledamp.control import robustness as rb
from cabledamp.control.fault_logic import FAULT_BITS
from cabledamp.core.errors import InputError
from cabledamp.numerics.controller_functions import controller_function


@pytest.fixture(scope="module")
def ctrl():
    from cabledamp.derivation.parameters import load_params

    return em.design_embedded_controller(load_params())


def _loop_with_gain(ctrl, j, g):
    """Closed loop of design plant and controller with the gain g at drive input j."""
    P = lp.delayed_plant(ctrl)
    K = lp.controller_system(ctrl)
    G = np.eye(2)
    G[j, j] = g
    Ap, Bp, Cp = P.A, P.B @ G, P.C
    Ac, Bc, Cc, Dc = K.A, K.B, K.C, K.D
    return np.vstack([np.hstack([Ap + Bp @ Dc @ Cp, Bp @ Cc]), np.hstack([Bc @ Cp, Ac])])


@pytest.mark.parametrize("j", [0, 1])
def test_gain_margin_against_eigenvalues(ctrl, j):
    """python-control's gain margin at a drive input is where the closed loop's eigenvalues
    reach the unit circle (an independent computation: no frequency response)."""
    m = rb.margins(ctrl, f"drive {j + 1} input")
    assert np.isfinite(m.gain_margin) and m.gain_margin > 2.0

    def rho(g):
        return np.max(np.abs(np.linalg.eigvals(_loop_with_gain(ctrl, j, g))))

    assert rho(1.0) < 1.0
    lo, hi = 1.0, 1.5 * m.gain_margin
    assert rho(hi) > 1.0
    for _ in range(40):  # bisection on the first crossing of the unit circle
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if rho(mid) < 1.0 else (lo, mid)
    assert abs(lo - m.gain_margin) / m.gain_margin < 0.02


def test_measurement_margins_against_direct_frequency_response(ctrl):
    """Phase margin at x_n from a direct evaluation of the broken loop C (zI - A)^-1 B + D."""
    m = rb.margins(ctrl, "x_n measurement")
    P = lp.delayed_plant(ctrl)
    K = lp.controller_system(ctrl)
    Ts = ctrl.Ts
    w = np.linspace(1.0, np.pi / Ts, 6000)

    def resp(A, B, C, D, z):
        return C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B) + D

    L = []
    for wk in w:
        z = np.exp(1j * wk * Ts)
        Gp = resp(P.A, P.B, P.C, np.zeros((3, 2)), z)
        Gk = resp(K.A, K.B, K.C, K.D, z)
        G = Gp @ Gk  # measurement in -> measurement out (u = K y: negative feedback inside)
        # the other two measurements closed (positive, as the controller's sign is in K)
        g11, g1o, go1, goo = G[0, 0], G[0, 1:], G[1:, 0], G[1:, 1:]
        L.append(-(g11 + g1o @ np.linalg.solve(np.eye(2) - goo, go1)))
    L = np.array(L)
    cross = np.where(np.diff(np.sign(np.abs(L) - 1.0)))[0]
    pms = 180.0 + np.degrees(np.angle(L[cross]))
    pms = np.abs(np.where(pms > 180, pms - 360, pms))  # the distance to -1 in phase
    assert abs(np.min(pms) - abs(m.phase_margin_deg)) < 1.0
    # balanced disk margin (skew 0): alpha = 2 min |1 + L| / |1 - L| ... never above 2 min |1 + L|
    alpha = np.min(2.0 * np.abs(1 + L) / np.abs(1 - L))
    assert abs(alpha - m.disk_alpha) < 0.02 * m.disk_alpha


def test_margins_report_all_breaks(ctrl):
    ms = rb.all_margins(ctrl)
    assert [m.where for m in ms] == list(rb.BREAKS)
    for m in ms:
        assert m.disk_alpha > 0.5 and m.gain_margin > 2.0
        assert m.disk_gain[0] < 1.0 < m.disk_gain[1]
    with pytest.raises(InputError):
        rb.margins(ctrl, "nowhere")


def _override(n, k0, j, value, length=1):
    vals, mask = np.zeros((n, 4)), np.zeros((n, 4))
    vals[k0 : k0 + length, j] = value
    mask[k0 : k0 + length, j] = 1.0
    return vals, mask


@pytest.mark.parametrize(
    "j, value",
    [(0, np.nan), (0, np.inf), (1, -np.inf), (0, "jump")],
    ids=["nan", "inf", "-inf", "jump"],
)
def test_fault_fades_and_recovers(ctrl, params, j, value):
    n, k0 = 600, 300
    wb = np.sqrt(params["k"] / params["m"])

    def w(t):
        return 2.0 * np.sin(wb * t)

    v = ctrl.info.y_op[0] + 0.01 if value == "jump" else value
    res = cl.simulate_embedded(params, ctrl, n, w, meas_override=_override(n, k0, j, v))
    ref = cl.simulate_embedded(params, ctrl, n, w)
    assert np.all(np.isfinite(res.s)) and np.all(np.isfinite(res.u))
    # the command of the faulty sample reaches the drives n_delay samples later: the feedback
    # of the predicted state with a falling share, no step
    nd = ctrl.info.n_delay
    assert np.abs(res.u[k0 + nd] - res.u[k0 + nd - 1]).max() <= 0.5
    names = ctrl.info.s_names
    assert res.s[-1, names.index("n_faults")] == 1.0
    assert np.abs(res.u).max() <= ctrl.info.i_max
    # recovered: the tip motion is back on the undisturbed loop's
    dev = np.abs(res.x_n[-100:] - ref.x_n[-100:]).max()
    assert dev < 0.05 * np.abs(ref.x_n[-100:] - ctrl.info.x_op[0]).max()


def test_stuck_encoder_flagged_and_fmu_function_has_it(ctrl, params):
    n, k0 = 300, 200
    wb = np.sqrt(params["k"] / params["m"])
    r0 = cl.simulate_embedded(params, ctrl, n, lambda t: 2.0 * np.sin(wb * t))
    frozen = r0.traj["phi2"][k0]  # drive 2 travels most at the beam's frequency
    res = cl.simulate_embedded(
        params,
        ctrl,
        n,
        lambda t: 2.0 * np.sin(wb * t),
        meas_override=_override(n, k0, 2, frozen, length=n - k0),
    )
    names = ctrl.info.s_names
    # left out of the update, not a fault: the feedback goes on with the other sensors
    assert res.s[-1, names.index("n_stuck")] > 0 and res.s[-1, names.index("n_faults")] == 0
    assert np.all(np.isfinite(res.s))
    # the FMU compiles controller_function(design).step: the same fault handling
    f = controller_function(ctrl)
    s = np.asarray(ctrl.s0)
    u, s1 = (np.array(v).ravel() for v in f.step([np.nan, 0.0, 0.0, 0.0], s))
    assert np.allclose(u, ctrl.info.u_pre) and np.all(np.isfinite(s1))
    u3, _, fault = (np.array(v).ravel() for v in f.step_fault([np.inf, 0.0, 0.0, 0.0], s))
    assert np.allclose(u3, ctrl.info.u_pre) and fault[0] == em.FAULT_BITS["range"]
    assert fault[1] == 1.0


def test_box_file_checks():
    b = rb.box_from_table({"k_L": [-0.1, 0.1], "extra_delay": [0, 2]})
    assert b.k_L == (-0.1, 0.1) and b.extra_delay == (0, 2) and b.T_a == rb.Box().T_a
    for bad in ({"k_L": [0.1]}, {"nope": [0, 1]}, {"extra_delay": [0.5, 1]}, {"T_a": [-1, 0]}):
        with pytest.raises(InputError):
            rb.box_from_table(bad)
    assert len(rb.corners(rb.Box())) == 64
    assert len(rb.draws(rb.Box(), 5)) == 5


@pytest.mark.parametrize(
    "which",
    [
        "d+1 Ta2ms tc0 kL+20% I+20%/+20% kt-10%/-10%",
        "d+1 Ta2ms tc0 kL-20% I-20%/-20% kt+10%/+10%",
    ],
)
def test_nonlinear_corner(ctrl, params, which):
    """Worst-delay, worst-lag corners on the nonlinear model: every criterion met."""
    case = next(c for c in rb.corners(rb.Box()) if c.name == which)
    out = rb.nonlinear_check(ctrl, params, case)
    assert out.passed, out.row()


def test_start_where_the_tracker_reads_the_design_point(ctrl, params):
    """Softer cables alone: the tip rests where the design put it (balanced preloads), the
    drives wind further.  The first sample sets every reading's reference, so an unchanged
    tracker reading beside encoders far from the design's angles is no frozen tracker."""
    case = rb.Case("kL-20%", 0, 0.0, (0.0, 0.0), -0.2, (0.0, 0.0), (0.0, 0.0))
    rest, design = cd.operating_point(case.stand(params)).x, cd.operating_point(params).x
    assert abs(rest[0] - design[0]) < 1e-9  # the same tip reading at rest
    assert abs(rest[1] - design[1]) > 10 * ctrl.info.fault_limits["frozen_dphi1"]
    out = rb.nonlinear_check(ctrl, params, case)
    assert out.pulse_faults == 0 and out.faults == 0, out.row()


@pytest.mark.slow
def test_nonlinear_check_can_fail(params):
    """The same check flags the delay-free design with a fast observer on a delayed stand."""
    old = em.design_embedded_controller(
        dict(params, n_delay=0),
        design="experiment",
        noise={"sigma_i": 0.05, "sigma_xn": 1e-5, "sigma_phi1": 1e-5, "sigma_phi2": 1e-5},
    )
    case = rb.Case("d+1", 1, 0.0, (0.0, 0.0), 0.0, (0.0, 0.0), (0.0, 0.0))
    out = rb.nonlinear_check(old, params, case)
    assert not out.passed


# ------------------------------------------------ the generated C controller in the loop
def test_generated_c_controller_on_a_nonlinear_corner(ctrl, params, c_controller):
    """The compiled controller.c closes the loop on the worst corner's nonlinear stand (lag,
    friction, one more sample of delay; plant by the model value with effects): the same
    currents as the Python loop, at rest no ripple above the criterion.  No sample is a fault;
    a drive that dry friction holds while the tip moves reads as a stuck encoder (its bit,
    left out of the update, the feedback on) for a few dozen samples at most."""
    from cabledamp.derivation.effects import build_model, param_values
    from cabledamp.numerics.casadi_functions import plant_ode, rk4_step
    from cabledamp.numerics.simulate import equilibrium

    case = rb.Case("lag+friction+delay", 1, 2e-3, (0.015, 0.015), -0.2, (-0.2, -0.2), (-0.1, -0.1))
    stand = case.stand(params)
    model = build_model(stand)
    assert {"actuator_lag", "coulomb_friction"} <= set(model.effects)
    step = rk4_step(plant_ode(model), 4)
    pv = param_values(model, stand)
    u_pre = np.asarray(ctrl.info.u_pre)
    x = equilibrium(model, stand, u_pre)
    s = np.asarray(ctrl.s0, float)
    nd = ctrl.info.n_delay + case.extra_delay
    way = [u_pre] * nd
    n = 1500
    xs, us, stuck = [], [], 0
    for k in range(n):
        w = 1.0 if 0.01 <= k * ctrl.Ts < 0.02 else 0.0
        u_cmd, s, fault = c_controller([x[0], x[1], x[2], 0.0], s)
        assert int(fault[0]) in (0, FAULT_BITS["stuck"])
        stuck += int(fault[0]) != 0
        u, way = way[-1], [u_cmd, *way[:-1]]
        xs.append(x[0])
        us.append(u)
        x = np.array(step(x, u, [0.0, 0.0, w], pv, ctrl.Ts)).ravel()
    xs, us = np.array(xs), np.array(us)
    ref = cl.simulate_embedded(
        stand, ctrl, n, lambda t: np.where((t >= 0.01) & (t < 0.02), 1.0, 0.0), io_delay=nd
    )
    assert np.abs(us - ref.u).max() < 1e-6
    assert stuck <= 100
    tail = xs[-500:]
    assert tail.max() - tail.min() <= rb.CRITERIA["ripple_m"]
    assert np.abs(us).max() < ctrl.info.i_max


@pytest.mark.slow
def test_robustness_command(tmp_path, capsys):
    from cabledamp.cli import main

    box = tmp_path / "box.toml"
    box.write_text(
        "extra_delay = [1, 1]\nT_a = [2e-3, 2e-3]\ntau_c = [0.015, 0.015]\n"
        "k_L = [-0.2, -0.2]\nI = [0.2, 0.2]\nk_t = [-0.1, -0.1]\n"
    )
    out = tmp_path / "r.json"
    assert main(["robustness", "--box", str(box), "--json", str(out)]) == 0
    import json

    res = json.loads(out.read_text())
    assert res["total"] == 1 and res["passed"] == 1
    assert [m["where"] for m in res["margins"]] == list(rb.BREAKS)
    text = capsys.readouterr().out
    assert "| break |" in text and "1 of 1 cases meet all" in text
    bad = tmp_path / "bad.toml"
    bad.write_text("k_L = [0.2, -0.2]\n")
    assert main(["robustness", "--box", str(bad)]) == 2
    assert "k_L" in capsys.readouterr().err


def test_box_from_identification():
    ident = {
        "parameters": {"k_L": 16000.0, "I_1": 8e-4, "I_2": 9e-4, "k_t1": 0.15, "k_t2": 0.2},
        "std_errors": {"k_L": 160.0, "I_1": 8e-6, "I_2": 2.7e-5, "k_t1": 1.5e-3, "k_t2": 1e-3},
    }
    b = rb.box_from_identification(ident)
    assert b.k_L == pytest.approx((-0.03, 0.03))
    assert b.I == pytest.approx((-0.09, 0.09))
    assert b.k_t == pytest.approx((-0.03, 0.03))
    assert b.T_a == rb.Box().T_a
    with pytest.raises(InputError):
        rb.box_from_identification({"parameters": {}})


# ------------------------------------------------ the box at a small tip-force amplitude
COMBINED = "d+1 Ta2ms tc0.015 kL-20% I+20%/+20% kt-10%/-10%"


@pytest.fixture(scope="module")
def combined_run(ctrl):
    """The box's combined corner (delay, lag, friction, soft cables, weak drives) at 2 N and
    0.5 N: one box run shared by the tests below."""
    from cabledamp.derivation.parameters import load_params

    box = rb.Box(
        extra_delay=(1, 1), T_a=(2e-3, 2e-3), tau_c=(0.015, 0.015), k_L=(-0.2, -0.2),
        I=(0.2, 0.2), k_t=(-0.1, -0.1),
    )  # fmt: skip
    return rb.run_box(ctrl, load_params(), box)


def test_box_run_has_both_amplitudes(ctrl, combined_run):
    from cabledamp.reports.robustness import markdown

    assert combined_run.amplitudes == rb.SINE_AMPLITUDES == (2.0, 0.5)
    s = combined_run.summary()
    assert s["sine_amplitudes_N"] == [2.0, 0.5]
    assert [a["amplitude_N"] for a in s["amplitudes"]] == [2.0, 0.5]
    row = s["cases"][0]
    assert row["case"] == COMBINED
    assert [a["amplitude_N"] for a in row["amplitudes"]] == [2.0, 0.5]
    # the keys of one amplitude stay those of the first (2 N)
    assert row["band_db"] == row["amplitudes"][0]["band_db"]
    assert s["passed"] == s["amplitudes"][0]["passed"]
    text = markdown(combined_run, ctrl, None)
    assert "worst 2-15 Hz 2 N [dB]" in text and "worst 2-15 Hz 0.5 N [dB]" in text
    assert "1 of 1 cases meet all at 2 N" in text and "0 of 1 cases meet all at 0.5 N" in text


def test_criteria_that_hold_at_both_amplitudes(combined_run):
    """At 2 N the combined corner meets the band by 0.35 dB, at 0.5 N the resonance by
    30 dB and 2 and 5 Hz by 0.9 and 2.2 dB: each asserted with part of its margin."""
    out = combined_run.outcomes[0]
    two, half = out.sines
    assert out.met_at(0) and out.passed
    assert two.band_db <= rb.CRITERIA["band_db"] - 0.2
    assert half.resonance_db <= rb.CRITERIA["resonance_db"] - 25.0
    assert half.at(2.0).db <= rb.CRITERIA["band_db"] - 0.5
    assert half.at(5.0).db <= rb.CRITERIA["band_db"] - 1.5
    assert out.failing(1) == ["band_db"] and not out.passed_all


def test_small_amplitude_shortfall_names_friction_with_numbers(ctrl, combined_run):
    """At 0.5 N the corner misses the band at 15 Hz: dry friction holds the drives, so the
    loop sits on the held-drive (position-mode) figure, while without friction it would meet
    the criterion; the report carries the reason with the numbers."""
    from cabledamp.reports.robustness import markdown

    (s,) = combined_run.shortfalls
    assert (s.case, s.amplitude, s.criterion, s.f_hz) == (COMBINED, 0.5, "band_db", 15.0)
    assert s.cause == "friction holds the drives"
    assert rb.CRITERIA["band_db"] < s.value_db < -8.0
    assert abs(s.value_db - s.held_db) < 0.3
    assert s.held_db > rb.CRITERIA["band_db"]  # even held drives miss it: physics
    assert s.frictionless_db < rb.CRITERIA["band_db"] - 1.0
    assert s.frictionless_torque_Nm < s.tau_c_Nm  # the damping asks less than breakaway
    assert s.drive_motion < 0.1
    assert s.friction_force_N == pytest.approx(0.75)
    text = markdown(combined_run, ctrl, None)
    assert f"`{COMBINED}`: {s.value_db:.2f} dB at 15 Hz with a 0.5 N sine" in text
    assert f"{s.held_db:.2f} dB" in text and "the drives stick" in text
    assert f"{s.torque_Nm * 1e3:.1f} mN m" in text and "0.75 N along a cable" in text
    per = combined_run.summary()["amplitudes"][1]
    assert per["failed_cases"] == [COMBINED] and per["shortfalls"][0]["reason"] == s.reason


def test_held_drive_figure_against_reduced_model(params):
    """The held-drive figure (position mode, Eq. (31)) equals the torque-mode model with the
    drive states removed (phi fixed, phid = 0), an independent reduction of the Jacobians."""
    from cabledamp.control import design as cd
    from cabledamp.control import frequency as fr
    from cabledamp.control import stiction as st

    stand = dict(params, k_L=0.8 * params["k_L"])
    tm = cd.torque_mode(stand)
    keep = [tm.states.index(q) for q in ("x_n", "xd_n")]
    A, E = tm.A[np.ix_(keep, keep)], tm.E_w[keep]
    for f in (2.0, 15.0):
        H = fr.frf(A, E, np.array([1.0, 0.0]), np.array([f]))[0]
        ref = 20 * np.log10(abs(H) / abs(fr.beam_frf(params, np.array([f]))[0]))
        assert st.held_drive_db(params, stand, f) == pytest.approx(ref, abs=1e-6)


def test_amplitudes_option_checked_first(capsys):
    from cabledamp.cli import main

    for bad in ("2,x", "0.5,0", "-1", ""):
        assert main(["robustness", "--amplitudes", bad]) == 2
        assert "--amplitudes" in capsys.readouterr().err
