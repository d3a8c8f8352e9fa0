"""The simulated sweep (the paper's dotted lines): H1 estimate, its error bar, agreement."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as sig

from cabledamp.control import design as cd
from cabledamp.control import frequency as fr
from cabledamp.control import sweep as sw
from cabledamp.control.embedded import design_embedded_controller


def test_sweep_cosine_covers_the_band():
    t = np.arange(0, 10.0, 1e-3)
    w = sw.sweep_cosine(t, 0.5, 20.0, 10.0, amplitude=2.0)
    assert np.abs(w).max() <= 2.0 + 1e-12
    assert abs(w[0]) < 1e-12 and abs(w[-1]) < 1e-3  # faded in and out
    # instantaneous frequency from the analytic signal, away from the fades
    phase = np.unwrap(np.angle(sig.hilbert(w)))
    f_inst = np.gradient(phase, t) / (2 * np.pi)
    mid = (t > 1.0) & (t < 9.0)
    expected = 0.5 + (20.0 - 0.5) * t[mid] / 10.0
    assert np.median(np.abs(f_inst[mid] - expected)) < 0.05


def test_h1_error_bar_is_calibrated():
    """On a known filter with output noise: the conditional variance G_nn / (n_d G_ww) is
    the actual one, and the coherence-based sigma_rel bounds the actual error (conservative,
    since the coherence deficit also holds the sweep's segment leakage)."""
    fs, n, nper = 1000.0, 10000, 1024
    b, a = sig.butter(2, 30.0, fs=fs)
    t = np.arange(n) / fs
    w = sw.sweep_cosine(t, 0.5, 20.0)
    y0 = sig.lfilter(b, a, w)
    rng = np.random.default_rng(5)
    exact, bar = [], []
    for _ in range(40):
        noise = rng.normal(scale=0.05, size=n)
        est = sw.h1_estimate(w, y0 + noise, fs, nper)
        band = (est.f > 3) & (est.f < 17)
        _, H = sig.freqz(b, a, worN=est.f[band], fs=fs)
        _, Gww = sig.welch(w, fs=fs, nperseg=nper)
        _, Gnn = sig.welch(noise, fs=fs, nperseg=nper)
        err = np.abs(est.H[band] - H)
        exact.append(err / np.sqrt(Gnn[band] / (est.n_d * Gww[band])))
        bar.append(err / (np.abs(H) * est.rel_std[band]))
    rms_exact = float(np.sqrt(np.mean(np.concatenate(exact) ** 2)))
    rms_bar = float(np.sqrt(np.mean(np.concatenate(bar) ** 2)))
    assert 0.8 < rms_exact < 1.25
    assert 0.1 < rms_bar < 1.0


@pytest.mark.parametrize("which", ["embedded", "continuous"])
def test_simulated_sweep_agrees_with_linear(which, params):
    loop = (
        design_embedded_controller(params) if which == "embedded" else cd.design(params, "K_place2")
    )
    res = sw.simulated_sweep(params, loop, duration=8.0, amplitude=2.0)
    assert res.band.sum() >= 10
    assert res.est.coherence[res.band].min() > 0.95
    assert res.agrees(), (res.errors() / res.tolerance()).max()
    # the comparison can fail: the same estimate is far from the uncontrolled response
    d = cd.design(params, "K_place2")
    H_open = fr.design_frf(d, res.est.f, controlled=False)
    err_open = np.abs(res.est.H[res.band] - H_open[res.band]) / np.abs(H_open[res.band])
    assert np.any(err_open > res.tolerance())


@pytest.mark.slow
def test_simulated_sweep_other_params_discrete_at_2khz(other_params):
    ctrl = design_embedded_controller(other_params)
    assert ctrl.Ts == pytest.approx(5e-4)
    res = sw.simulated_sweep(other_params, ctrl, duration=6.0, amplitude=2.0)
    assert res.agrees()
    # the discrete loop keeps its linear reduction at the beam's resonance
    red = fr.reduction(other_params, lambda f: fr.sampled_loop_frf(ctrl, f))
    assert red["at_resonance_db"] <= -20.0


@pytest.mark.slow
def test_sampled_loop_frf_tends_to_continuous(params):
    """At a short sample time the discrete observer loop approaches the continuous design."""
    d = cd.design(params, "experiment")
    f = np.array([1.0, 5.0, fr.beam_resonance_hz(params), 15.0])
    H_c = fr.design_frf(d, f)
    errs = []
    for Ts in (1e-3, 2.5e-4):
        ctrl = design_embedded_controller(dict(params, Ts=Ts, n_delay=0), design="experiment")
        errs.append(np.max(np.abs(fr.sampled_loop_frf(ctrl, f) - H_c) / np.abs(H_c)))
    assert errs[1] < errs[0] < 0.1
