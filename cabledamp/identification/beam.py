"""Beam parameters from a free-decay record, Sec. 2.1.1 (Eqs. (7)-(13)).

The paper reads two periods and two peaks off the oscilloscope.  Here the whole decay is used:
the accelerometer signal is fitted by a damped cosine with an offset,

    a(t) = c + A exp(-sigma t) cos(omega_d t + phi),

by nonlinear least squares (scipy.optimize.least_squares), started from the spectrum peak
(frequency) and a regression of the Hilbert envelope's logarithm (decay rate).  Then, with the
formulas of `cabledamp.derivation.beam`:

* Eq. (7): f_d = omega_d / 2 pi;
* Eq. (8): the logarithmic decrement over a time span dt, delta = sigma dt (reported per
  period, dt = 1/f_d, and over the fitted span);
* Eq. (9): zeta from delta, f_d and dt;  Eq. (10): f = f_d / sqrt(1 - zeta^2);
* Eq. (11): k = 3 E J / L^3;  Eq. (13): m = k / (2 pi f)^2, b = 2 zeta (2 pi f) m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import hilbert

from cabledamp.core.errors import InputError
from cabledamp.core.records import Record
from cabledamp.derivation import beam
from cabledamp.numerics.signals import lowpass


@dataclass(frozen=True)
class DecayFit:
    """The damped-cosine fit of a decay record."""

    f_d_hz: float
    sigma: float  # 1/s, decay rate of the envelope
    amplitude: float
    offset: float
    phase: float
    std_f_d_hz: float
    std_sigma: float
    t_start: float
    t_span: float
    residual_rms: float
    nrmse: float


def _start_index(a: np.ndarray, fs: float) -> int:
    """Where the decay starts: the envelope maximum (skips a quiet pre-trigger part)."""
    env = np.abs(hilbert(a - np.median(a)))
    smooth = lowpass(env, fs, min(2.0, 0.2 * fs))
    return int(np.argmax(smooth[: max(len(a) // 2, 1)]))


def fit_decay(record: Record, column: str = "a") -> DecayFit:
    """Fit c + A exp(-sigma t) cos(omega_d t + phi) to the decay (raises InputError)."""
    t_all, a_all = record.t, record[column]
    fs = record.fs
    if np.ptp(a_all) == 0.0:
        raise InputError(record.source, column, "the signal is constant: no decay to identify")
    i0 = _start_index(a_all, fs)
    t = t_all[i0:] - t_all[i0]
    a = a_all[i0:]
    if len(t) < 100:
        raise InputError(record.source, column, "the decay is too short to fit; record longer")
    # start values: offset from the tail median, frequency from the spectrum peak
    c0 = float(np.median(a[len(a) // 2 :]))
    x = a - c0
    win = np.hanning(len(x))
    spec = np.abs(np.fft.rfft(x * win))
    spec[0] = 0.0
    k = int(np.argmax(spec))
    if 0 < k < len(spec) - 1:  # parabolic interpolation of the log spectrum
        y0, y1, y2 = np.log(spec[k - 1 : k + 2] + 1e-300)
        k_frac = k + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
    else:
        k_frac = float(k)
    f_d0 = float(k_frac * fs / len(x))
    if f_d0 <= 0 or f_d0 * t[-1] < 3.0:
        raise InputError(
            record.source, column, "fewer than three oscillation periods; record a longer decay"
        )
    # decay rate: regression of the log Hilbert envelope where it stands above the noise
    env = lowpass(np.abs(hilbert(x)), fs, min(f_d0 / 2, 0.2 * fs))
    noise = float(np.std(x - lowpass(x, fs, min(3 * f_d0, 0.45 * fs))))
    cut = max(int(0.05 * len(x)), int(fs / f_d0))
    sel = np.arange(len(x)) > cut
    sel &= np.arange(len(x)) < len(x) - cut
    sel &= env > 5.0 * max(noise, 1e-12 * float(np.max(env)))
    if sel.sum() < 10:
        raise InputError(record.source, column, "the oscillation is buried in noise")
    slope, intercept = np.polyfit(t[sel], np.log(env[sel]), 1)
    sigma0 = max(-float(slope), 1e-6)
    amp0 = float(np.exp(intercept))
    phase0 = float(
        np.angle(np.sum(x[: int(fs / f_d0)] * np.exp(-2j * np.pi * f_d0 * t[: int(fs / f_d0)])))
    )

    def model(p: np.ndarray) -> np.ndarray:
        c, amp, sig, w, ph = p
        return c + amp * np.exp(-sig * t) * np.cos(w * t + ph)

    p0 = np.array([c0, amp0, sigma0, 2 * np.pi * f_d0, phase0])
    scale = np.array([amp0, amp0, sigma0 + 0.1, 2 * np.pi * f_d0, 1.0])
    sol = least_squares(lambda p: model(p) - a, p0, x_scale=scale, method="lm")
    c, amp, sig, w, ph = sol.x
    if amp < 0:
        amp, ph = -amp, ph + np.pi
    resid = sol.fun
    dof = max(len(a) - 5, 1)
    s2 = float(resid @ resid) / dof
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * s2
        std = np.sqrt(np.abs(np.diag(cov)))
    except np.linalg.LinAlgError:
        std = np.full(5, np.nan)
    if not (sig > 0):
        raise InputError(
            record.source, column, "the oscillation does not decay; this is not a free-decay record"
        )
    if w <= 0 or w / (2 * np.pi) >= fs / 2:
        raise InputError(record.source, column, "no oscillation frequency below fs/2 found")
    fitted = model(sol.x) - c
    rms_sig = float(np.sqrt(np.mean(fitted**2)))
    rms_res = float(np.sqrt(np.mean(resid**2)))
    if rms_res > 0.5 * rms_sig:
        raise InputError(
            record.source,
            column,
            f"the record is not a damped oscillation (fit residual {rms_res:.3g} against signal "
            f"{rms_sig:.3g}); record the free decay of the deflected beam",
        )
    return DecayFit(
        f_d_hz=float(w / (2 * np.pi)),
        sigma=float(sig),
        amplitude=float(amp),
        offset=float(c),
        phase=float(ph),
        std_f_d_hz=float(std[3] / (2 * np.pi)),
        std_sigma=float(std[2]),
        t_start=float(t_all[i0]),
        t_span=float(t[-1]),
        residual_rms=rms_res,
        nrmse=rms_res / rms_sig,
    )


@dataclass(frozen=True)
class BeamResult:
    """Eqs. (7)-(13) from a decay fit."""

    fit: DecayFit
    log_decrement: float  # per period
    zeta: float
    f_hz: float
    k: float
    m: float
    b: float
    std_zeta: float

    def as_dict(self) -> dict[str, float | dict[str, float]]:
        """JSON form (the documented keys first)."""
        fit = self.fit
        return {
            "f_d_hz": fit.f_d_hz,
            "zeta": self.zeta,
            "f_hz": self.f_hz,
            "k": self.k,
            "m": self.m,
            "b": self.b,
            "log_decrement": self.log_decrement,
            "log_decrement_over_span": fit.sigma * fit.t_span,
            "span_s": fit.t_span,
            "sigma": fit.sigma,
            "offset": fit.offset,
            "amplitude": fit.amplitude,
            "t_start": fit.t_start,
            "fit_nrmse": fit.nrmse,
            "std_errors": {"f_d_hz": fit.std_f_d_hz, "zeta": self.std_zeta},
        }


def identify_beam(record: Record, E: float, J: float, L: float, column: str = "a") -> BeamResult:
    """Damped frequency, log decrement, zeta, f, k, m, b of the beam (Eqs. (7)-(13))."""
    for name, value in (("E", E), ("J", J), ("L", L)):
        if not (math.isfinite(value) and value > 0):
            raise InputError("identify-beam", name, f"must be positive, got {value!r}")
    fit = fit_decay(record, column)
    period = 1.0 / fit.f_d_hz
    delta = fit.sigma * period  # Eq. (8) over one period
    zeta = beam.damping_from_decrement(delta, fit.f_d_hz, period)
    f = beam.undamped_frequency(fit.f_d_hz, zeta)
    k = beam.cantilever_stiffness(E, J, L)
    m, b = beam.mass_and_damping(k, f, zeta)
    # zeta = sigma / sqrt(sigma^2 + omega_d^2): first-order propagation of the fit's errors
    wd = 2 * np.pi * fit.f_d_hz
    r = math.hypot(fit.sigma, wd)
    dz_ds = wd**2 / r**3
    dz_dw = -fit.sigma * wd / r**3
    std_zeta = math.hypot(dz_ds * fit.std_sigma, dz_dw * 2 * np.pi * fit.std_f_d_hz)
    return BeamResult(fit, delta, zeta, f, k, m, b, std_zeta)
