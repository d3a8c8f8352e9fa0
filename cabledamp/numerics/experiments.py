"""Records to rehearse on: the paper's experiments (Sec. 2.1) run on the nonlinear model.

* `sweep_experiment`: a sweep-cosine current (0.5 -> 30 Hz) on one drive about its preload
  current, a constant preload current on the other, the cart at rest, sampled at 1 kHz
  (Secs. 2.1.2-2.1.3).  The record has the record format's columns ``t, i1, i2, phi1, phi2, x, x_n,
  w``.
* `decay_experiment`: the free decay of the initially deflected beam measured by an
  accelerometer with an offset (Sec. 2.1.1, Fig. 5); columns ``t, a``.

The plant is `cabledamp.derivation.effects.build_model(params)`: any of the named
effects is on when its keys are in ``params`` (the measurement delay is applied to the recorded
``x_n`` by `cabledamp.numerics.simulate.measured_x_n`).  Measurement imperfections, all scaled by
``noise`` (0 = clean record):

=================  ===========================================================================
channel            imperfection at ``noise = 1``
=================  ===========================================================================
``x``, ``x_n``     laser tracker (`cabledamp.core.sensors.Sensors` of the parameter set):
                   white noise ``sigma_xn``, readings in steps of ``xn_resolution``, and a slow
                   drift (three sines below 0.3 Hz, 20 um RMS in all, independent per channel)
``phi1, phi2``     drive encoders: white noise ``sigma_phi``, readings in steps of
                   2 pi / ``enc_counts_i`` rad
``i1, i2``         current sensor: white noise 10 mA RMS, offset drift 3 mA RMS below 0.3 Hz
``a``              accelerometer: white noise 2 mV RMS (the offset is ``offset``)
=================  ===========================================================================

The noise and the drifts scale with ``noise``; the readings' steps are the sensors' own for
any ``noise > 0`` (a resolution does not scale), and ``noise = 0`` gives continuous readings.

Sign convention: positive ``i1`` tensions cable 1, negative ``i2`` tensions cable 2.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm
from scipy.signal import chirp

from cabledamp.core.errors import InputError
from cabledamp.core.params import PARAMETER_NAMES, Params, controller_setting
from cabledamp.core.sensors import Sensors, quantize
from cabledamp.derivation.effects import build_model
from cabledamp.numerics.simulate import cable_forces, measured_x_n, preload_currents, simulate

# noise levels at noise = 1 besides the parameter set's sensors (see the module docstring)
TRACKER_DRIFT = 20e-6  # m RMS
CURRENT_NOISE = 10e-3  # A RMS
CURRENT_DRIFT = 3e-3  # A RMS
ACCEL_NOISE = 2e-3  # V RMS
DRIFT_BAND = (0.02, 0.25)  # Hz: every drift component lies below 0.3 Hz

# sweep amplitude: a fraction of the swept drive's preload current, reduced where the
# effect-free model would let a cable tension fall below TAUT_MARGIN of the preload
DEFAULT_AMPLITUDE_FRACTION = 0.4
TAUT_MARGIN = 0.25

# the accelerometer of the decay test
ACCEL_SENSITIVITY = 0.1  # V per m/s^2
DECAY_DEFLECTION = 1.5e-3  # m, initial tip deflection


def _preload(params: Params, preload: float | None) -> np.ndarray:
    """The preload currents of a requested tension (positive, in N; default ``F_pre``)."""
    force = controller_setting(params, "F_pre") if preload is None else float(preload)
    if not math.isfinite(force) or force <= 0.0:
        raise InputError("simulate-experiment", "preload", "must be a positive tension in N")
    return preload_currents(params, force)


def drift(t: np.ndarray, rms: float, rng: np.random.Generator, n_sines: int = 3) -> np.ndarray:
    """A slow drift: ``n_sines`` sines at random frequencies below 0.3 Hz, total RMS ``rms``."""
    out = np.zeros_like(t)
    for _ in range(n_sines):
        f = rng.uniform(*DRIFT_BAND)
        out += math.sqrt(2.0) * np.sin(2 * math.pi * f * t + rng.uniform(0, 2 * math.pi))
    return out * rms / math.sqrt(n_sines)


def sample_grid(duration: float, fs: float, source: str = "simulate-experiment") -> np.ndarray:
    """The sample instants of a record of ``duration`` s at ``fs`` Hz (at least 200)."""
    if not (math.isfinite(duration) and duration > 0):
        raise InputError(source, "duration", "must be a positive number of seconds")
    if not (math.isfinite(fs) and fs > 0):
        raise InputError(source, "fs", "must be a positive sampling rate in Hz")
    n = int(round(duration * fs))
    if n < 200:
        raise InputError(source, "duration", "gives fewer than 200 samples; record longer")
    return np.arange(n) / fs


def sweep_currents(
    params: Params,
    drive: int,
    t: np.ndarray,
    f0: float,
    f1: float,
    amplitude: float,
    preload: float | None = None,
    method: str = "logarithmic",
) -> np.ndarray:
    """Commanded currents (N x 2): preload on both drives, a sweep cosine added on ``drive``."""
    source = "simulate-experiment"
    if drive not in (1, 2):
        raise InputError(source, "drive", "must be 1 or 2")
    fs = 1.0 / float(t[1] - t[0])
    if not (0 < f0 < f1 < fs / 2):
        raise InputError(source, "f0", f"need 0 < f0 < f1 < fs/2 = {fs / 2:g} Hz")
    if method not in ("logarithmic", "linear"):
        raise InputError(source, "method", "must be 'logarithmic' or 'linear'")
    i_pre = _preload(params, preload)
    u = np.tile(i_pre, (len(t), 1))
    u[:, drive - 1] += amplitude * chirp(t, f0, t[-1], f1, method=method)
    return u


def taut_amplitude(
    params: Params,
    drive: int,
    t: np.ndarray,
    f0: float = 0.5,
    f1: float = 30.0,
    preload: float | None = None,
    method: str = "logarithmic",
) -> float:
    """The default sweep amplitude [A] on the grid t.

    40 % of the swept drive's preload current, reduced where the effect-free model (Eqs.
    (1)-(6) of the parameter set) would let a cable tension fall below 25 % of the preload.
    """
    i_pre = _preload(params, preload)
    amp = DEFAULT_AMPLITUDE_FRACTION * abs(i_pre[drive - 1])
    base = {k: v for k, v in params.items() if k in PARAMETER_NAMES or k == "F_pre"}
    u = sweep_currents(base, drive, t, f0, f1, amp, preload, method)
    traj = simulate(base, t, u)
    forces = cable_forces(base, traj)
    f_pre = controller_setting(params, "F_pre") if preload is None else float(preload)
    dip = float(np.max(f_pre - forces.min(axis=0)))
    allowed = (1.0 - TAUT_MARGIN) * f_pre
    return amp if dip <= allowed else amp * allowed / dip


def sweep_experiment(
    params: Params,
    drive: int,
    duration: float = 60.0,
    fs: float = 1000.0,
    f0: float = 0.5,
    f1: float = 30.0,
    amplitude: float | None = None,
    preload: float | None = None,
    noise: float = 1.0,
    seed: int = 0,
    method: str = "logarithmic",
) -> dict[str, np.ndarray]:
    """A sweep-cosine record (Secs. 2.1.2-2.1.3) in the record format's columns.

    ``drive`` (1 or 2) gets ``i_pre + amplitude * cos(sweep f0 -> f1)``, the other drive its
    constant preload current; ``preload`` is the cable tension in N at rest (default ``F_pre``).
    ``amplitude`` [A] defaults to 40 % of the swept drive's preload current, reduced where the
    effect-free model would slacken a cable.  ``method`` is scipy's chirp law ("logarithmic" or
    "linear").  The plant starts at rest under the first sample's currents.
    """
    source = "simulate-experiment"
    if not (math.isfinite(noise) and noise >= 0):
        raise InputError(source, "noise", "must be a non-negative scale (0 = clean)")
    t = sample_grid(duration, fs, source)
    if amplitude is None:
        amplitude = taut_amplitude(params, drive, t, f0, f1, preload, method)
    elif not (math.isfinite(amplitude) and amplitude > 0):
        raise InputError(source, "amplitude", "must be a positive current in A")
    u = sweep_currents(params, drive, t, f0, f1, float(amplitude), preload, method)
    model = build_model(params)
    traj = simulate(params, t, u, model=model)
    return _read(
        params, t, u, traj["phi1"], traj["phi2"], measured_x_n(model, params, traj), noise, seed
    )


def _read(
    params: Params,
    t: np.ndarray,
    u: np.ndarray,
    phi1: np.ndarray,
    phi2: np.ndarray,
    x_n: np.ndarray,
    noise: float,
    seed: int,
) -> dict[str, np.ndarray]:
    """The record's columns: the true signals through the stand's sensors (module docstring)."""
    rng = np.random.default_rng(seed)
    n = len(t)
    sensors = Sensors.of(params)
    step_x, step_1, step_2 = sensors.steps if noise > 0 else (0.0, 0.0, 0.0)

    def tracker(true: np.ndarray) -> np.ndarray:
        seen = (
            true
            + noise * sensors.sigma_xn * rng.standard_normal(n)
            + noise * drift(t, TRACKER_DRIFT, rng)
        )
        return quantize(seen, step_x)

    def current(true: np.ndarray) -> np.ndarray:
        return (
            true
            + noise * CURRENT_NOISE * rng.standard_normal(n)
            + noise * drift(t, CURRENT_DRIFT, rng)
        )

    def encoder(true: np.ndarray, step: float) -> np.ndarray:
        return quantize(true + noise * sensors.sigma_phi * rng.standard_normal(n), step)

    i1, i2 = current(u[:, 0]), current(u[:, 1])
    x, xn = tracker(np.zeros(n)), tracker(x_n)
    return {
        "t": t,
        "i1": i1,
        "i2": i2,
        "phi1": encoder(phi1, step_1),
        "phi2": encoder(phi2, step_2),
        "x": x,
        "x_n": xn,
        "w": np.zeros(n),
    }


def beam_decay(params: Params, t: np.ndarray, deflection: float) -> np.ndarray:
    """Tip acceleration [m/s^2] of the free beam (cables off) released from ``deflection``.

    The beam of Eqs. (12)-(13), m x'' + b x' + k x = 0, with the second bending mode coupled
    to the tip where the parameter set holds ``m_2, k_2, b_2``.
    """
    m, k, b = params["m"], params["k"], params["b"]
    if all(key in params for key in ("m_2", "k_2", "b_2")):
        m2, k2, b2 = params["m_2"], params["k_2"], params["b_2"]
        M = np.diag([m, m2])
        K = np.array([[k + k2, -k2], [-k2, k2]])
        B = np.array([[b + b2, -b2], [-b2, b2]])
        q0 = np.linalg.solve(K, np.array([1.0, 0.0]))  # static shape under a tip force
        q0 *= deflection / q0[0]
    else:
        M, K, B = np.array([[m]]), np.array([[k]]), np.array([[b]])
        q0 = np.array([deflection])
    nq = len(q0)
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((nq, nq)), np.eye(nq)], [-Minv @ K, -Minv @ B]])
    step = expm(A * (t[1] - t[0]))
    z = np.concatenate([q0, np.zeros(nq)])
    acc = np.empty(len(t))
    for j in range(len(t)):
        acc[j] = (A @ z)[nq]
        z = step @ z
    return acc


def decay_experiment(
    params: Params,
    duration: float = 10.0,
    fs: float = 1000.0,
    noise: float = 1.0,
    seed: int = 0,
    offset: float = 4.42e-3,
    deflection: float = DECAY_DEFLECTION,
) -> dict[str, np.ndarray]:
    """A free-decay accelerometer record (Sec. 2.1.1): columns ``t`` [s] and ``a`` [V].

    The beam (``m``, ``k``, ``b`` of the parameter set) is released from ``deflection`` [m]; the
    accelerometer reads ``ACCEL_SENSITIVITY`` V per m/s^2 plus ``offset`` V (the paper's mean
    reading, 4.42 mV) and, scaled by ``noise``, 2 mV RMS white noise.
    """
    source = "simulate-experiment"
    if not (math.isfinite(noise) and noise >= 0):
        raise InputError(source, "noise", "must be a non-negative scale (0 = clean)")
    if not (math.isfinite(deflection) and deflection > 0):
        raise InputError(source, "deflection", "must be a positive tip deflection in m")
    t = sample_grid(duration, fs, source)
    rng = np.random.default_rng(seed)
    a = ACCEL_SENSITIVITY * beam_decay(params, t, deflection) + offset
    a = a + noise * ACCEL_NOISE * rng.standard_normal(len(t))
    return {"t": t, "a": a}
