"""Sensor dropouts and faults of 1 to 500 samples: the loop comes back without a bang.

Each case runs the nonlinear loop (Eqs. (1)-(6), with the box corner's effects) with and
without the fault (`cabledamp.control.faults`) and asks what docs/faults.md states: no
current reaches the drive limit or the tension floor because of the fault, no step between
samples above 1 A, and 1 s after the fault the currents are back on the fault-free loop's.
Moving stand: a 2 N sine at the beam's resonance, noise-free sensors, so every step is the
fault's.  Stand at rest: the design's sensor noise, which alone makes the currents step by
about 1.1 A a sample; there the fault may add no more than `NOISE_STEP_MARGIN_A` to it.
"""

from __future__ import annotations

import numpy as np
import pytest

from cabledamp.control import embedded as em
from cabledamp.control.faults import (
    STUDY_STANDS,
    Fault,
    FaultResponse,
    fault_response,
    study_stand,
)

STEP_LIMIT_A = 1.0
BACK_WITHIN_S = 1.0
NOISE_STEP_MARGIN_A = 0.15  # the fault's addition to the noise-driven largest step
FORCE_N = 2.0


@pytest.fixture(scope="module")
def ctrl():
    from cabledamp.derivation.parameters import load_params

    return em.design_embedded_controller(load_params())


def _response(ctrl, params, fault, corner, moving):
    stand, delay = study_stand(params, ctrl, STUDY_STANDS[corner])
    amp = FORCE_N if moving else 0.0
    return fault_response(params, ctrl, fault, amp, stand=stand, io_delay=delay, noisy=not moving)


def _assert_recovers(r: FaultResponse, moving: bool, corner: str = "nominal") -> None:
    """No bound reached, no step above the limit; 1 s after the fault the currents are back
    on the fault-free run's.  With dry friction (the box corners) stick and slip come at other
    instants after any disturbance, so there the tip's vibration is back instead: its RMS over
    the last second within 10 % of the fault-free run's."""
    assert not r.at_limit, r
    step_allowed = STEP_LIMIT_A if moving else max(STEP_LIMIT_A, r.ref_max_step_a)
    assert r.max_step_a <= step_allowed + (0.0 if moving else NOISE_STEP_MARGIN_A), r
    case = STUDY_STANDS[corner]
    if case is not None and max(case.tau_c) > 0 and moving:
        assert abs(r.tip_rms_ratio - 1.0) <= 0.1, r
    else:
        assert r.back_after_s <= BACK_WITHIN_S, r


@pytest.mark.parametrize("corner", list(STUDY_STANDS))
@pytest.mark.parametrize("moving", [True, False], ids=["moving", "rest"])
@pytest.mark.parametrize("samples", [20, 100, 500])
def test_tracker_dropout(ctrl, params, samples, moving, corner):
    r = _response(ctrl, params, Fault("x_n", "nan", samples), corner, moving)
    _assert_recovers(r, moving, corner)
    assert r.flagged == samples  # the dropout's samples, no false alarm after it


@pytest.mark.parametrize(
    "fault",
    [
        Fault("phi1", "inf", 100),
        Fault("phi2", "-inf", 500),
        Fault("x", "nan", 100),
        Fault("x_n", "range", 50),
        Fault("x_n", "jump", 5),
        Fault("phi1", "jump", 1),
        Fault("x_n", "nan", 1),
    ],
    ids=lambda f: f"{f.channel}-{f.kind}-{f.samples}",
)
@pytest.mark.parametrize("moving", [True, False], ids=["moving", "rest"])
def test_other_faults(ctrl, params, fault, moving):
    r = _response(ctrl, params, fault, "combined", moving)
    _assert_recovers(r, moving, "combined")
    assert r.flagged == fault.samples


@pytest.mark.parametrize("channel", ["x_n", "phi2"])
def test_reading_that_stops_updating_is_flagged(ctrl, params, channel):
    """A tracker (or encoder) repeating its last reading while the stand moves: flagged within
    the stated time, held at the preload, and back after it updates again."""
    r = _response(ctrl, params, Fault(channel, "frozen", 300), "nominal", True)
    _assert_recovers(r, True)
    detect = 0.05  # s: the dwell and a few samples of travel
    assert r.flagged + r.left_out >= 300 - int(detect / ctrl.Ts), r


def test_without_the_recovery_a_dropout_bangs(params):
    """The criteria can fail: feedback at once after the outage drives the currents to a bound."""
    from unittest import mock

    full = em.Recovery(hold=0, ramp=1, drop_units=0)
    with mock.patch.object(em, "recovery_schedule", lambda poles, limits: full):
        bare = em.design_embedded_controller(params)
    r = fault_response(params, bare, Fault("x_n", "nan", 100), FORCE_N, noisy=False)
    assert r.at_limit and r.max_step_a > 5.0


def test_recovery_schedule_from_the_observer(ctrl):
    rec = ctrl.info.recovery
    rho = np.max(np.abs(ctrl.info.observer_poles_z))
    assert rho**rec.hold <= em.FAULT_LIMITS["settle_decay"] < rho ** (rec.hold - 1)
    assert rec.ramp == int(em.FAULT_LIMITS["ramp_holds"]) * rec.hold
    # an outage of outage_full samples costs the whole hold and ramp
    assert rec.drop_units * em.FAULT_LIMITS["outage_full"] == (rec.ramp + rec.hold) * rec.unit


# ------------------------------------------------ through the generated C library
def _c_loop(ctrl, c_step, stand, n, w, delay, override):
    """generated/controller.c (ctypes) on the nonlinear stand: the currents the drives get."""
    from cabledamp.derivation.effects import build_model, param_values
    from cabledamp.numerics.casadi_functions import plant_ode, rk4_step
    from cabledamp.numerics.simulate import equilibrium

    model = build_model(stand)
    step = rk4_step(plant_ode(model), 4)
    pv = param_values(model, stand)
    u_pre = np.asarray(ctrl.info.u_pre)
    ix = [list(map(str, model.states)).index(s) for s in ("x_n", "phi1", "phi2")]
    x = equilibrium(model, stand, u_pre)
    s = np.asarray(ctrl.s0, float)
    way = [u_pre] * delay
    vals, mask = override
    us = np.empty((n, 2))
    for k in range(n):
        y = np.where(mask[k] > 0, vals[k], [x[ix[0]], x[ix[1]], x[ix[2]], 0.0])
        u_cmd, s, _ = c_step(list(y), s)
        u, way = (way[-1], [u_cmd, *way[:-1]]) if delay else (u_cmd, way)
        us[k] = u
        x = np.array(step(x, u, [0.0, 0.0, w(k * ctrl.Ts)], pv, ctrl.Ts)).ravel()
    return us


@pytest.mark.parametrize("corner", ["nominal", "combined"])
@pytest.mark.parametrize("samples", [20, 100, 500])
def test_generated_library_recovers_from_a_dropout(ctrl, params, c_controller, samples, corner):
    stand, delay = study_stand(params, ctrl, STUDY_STANDS[corner])
    wb = np.sqrt(params["k"] / params["m"])

    def w(t):
        return FORCE_N * np.sin(wb * t)

    n, k0 = 600 + samples + 1200, 600
    vals, mask = np.zeros((n, 4)), np.zeros((n, 4))
    vals[k0 : k0 + samples, 0], mask[k0 : k0 + samples, 0] = np.nan, 1.0
    u_c = _c_loop(ctrl, c_controller, stand, n, w, delay, (vals, mask))
    ref_c = _c_loop(ctrl, c_controller, stand, n, w, delay, (vals, 0 * mask))
    assert np.any(np.abs(u_c - ref_c) > 0.05)  # the dropout did reach the drives
    lim = ctrl.limits
    assert u_c[:, 0].max() < lim["i_max"] and u_c[:, 0].min() > lim["i1_floor"]
    assert u_c[:, 1].min() > -lim["i_max"] and u_c[:, 1].max() < lim["i2_ceiling"]
    assert np.abs(np.diff(u_c, axis=0)).max() <= STEP_LIMIT_A
    after = k0 + samples + int(BACK_WITHIN_S / ctrl.Ts)
    case = STUDY_STANDS[corner]
    if case is not None and max(case.tau_c) > 0:
        # dry friction: stick and slip come at other instants after any disturbance, the
        # currents settle on another cycle of the same size (within 20 %)
        ratio = np.std(u_c[after:], axis=0) / np.std(ref_c[after:], axis=0)
        assert np.all(np.abs(ratio - 1.0) <= 0.2), ratio
    else:
        assert np.abs(u_c[after:] - ref_c[after:]).max() <= 0.02
