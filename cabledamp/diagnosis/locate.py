"""Step 2 of the discrepancy workflow: where model and record disagree.

The residual of the identified paper model is localized

* per equation (drive 1, drive 2, beam: equation-error residuals of Eq. (1)) and per simulated
  channel (x_n, phi1, phi2): a subsystem that alone is off is a clue;
* in time (1 s windows: where the residual concentrates, at which sweep frequency);
* in frequency (the residual's spectrum against the input current's, their coherence, a
  spectral peak above the excited band, the phase of measured against simulated x_n and its
  slope -- a constant slope is a delay);
* by operating condition (near a drive's velocity reversal, with a computed cable tension near
  zero, at large amplitude).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.signal import coherence, csd, welch

from cabledamp.core.params import PARAMETER_NAMES
from cabledamp.diagnosis import fit
from cabledamp.numerics.simulate import Trajectory, cable_forces


def _nper(data: fit.Data) -> int:
    return int(min(len(data) // 4, 4 * data.fs))


def spectra(data: fit.Data, y_sim: np.ndarray) -> dict[str, np.ndarray]:
    """Welch spectra of the x_n residual and of the varied current, their coherence, and the
    phase and magnitude of measured over simulated x_n."""
    j = 0 if data.excited[0] else 1
    res = data.y[:, 0] - y_sim[:, 0]
    u = data.u[:, j] - data.u[:, j].mean()
    nper = _nper(data)
    f, p_res = welch(res, fs=data.fs, nperseg=nper)
    _, p_u = welch(u, fs=data.fs, nperseg=nper)
    _, coh = coherence(res, u, fs=data.fs, nperseg=nper)
    _, p_xy = csd(y_sim[:, 0], data.y[:, 0], fs=data.fs, nperseg=nper)
    _, p_xx = welch(y_sim[:, 0], fs=data.fs, nperseg=nper)
    h = p_xy / np.maximum(p_xx, 1e-300)
    return {
        "f": f,
        "residual_psd": p_res,
        "input_psd": p_u,
        "coherence": coh,
        "phase": np.angle(h),
        "magnitude": np.abs(h),
    }


def windows(data: fit.Data, y_sim: np.ndarray, seconds: float = 1.0) -> dict[str, np.ndarray]:
    """RMS of the x_n residual and of the measured x_n in consecutive windows."""
    n = int(round(seconds * data.fs))
    res = data.y[:, 0] - y_sim[:, 0]
    starts = np.arange(int(fit.BURN_IN_S * data.fs), len(data) - n + 1, n)
    rms_res = np.array([np.sqrt(np.mean(res[a : a + n] ** 2)) for a in starts])
    rms_meas = np.array([np.std(data.y[a : a + n, 0]) for a in starts])
    return {"t": data.t[starts] + seconds / 2, "residual_rms": rms_res, "signal_rms": rms_meas}


def instantaneous_frequency(data: fit.Data) -> np.ndarray:
    """Frequency of the varied current from its zero crossings (Hz, per sample)."""
    j = 0 if data.excited[0] else 1
    u = data.u[:, j] - np.median(data.u[:, j])
    u = fit.filtered_derivatives(u, data.fs, min(60.0, 0.3 * data.fs), nder=0)[0]
    cross = np.nonzero(np.diff(np.signbit(u)))[0]
    if len(cross) < 3:
        return np.zeros(len(data))
    tc = data.t[cross]
    fc = 0.5 / np.diff(tc)
    return np.interp(data.t, 0.5 * (tc[1:] + tc[:-1]), fc)


def _ratio(res: np.ndarray, sel: np.ndarray) -> float:
    """RMS of the residual where sel holds over its RMS elsewhere."""
    if sel.sum() < 10 or (~sel).sum() < 10:
        return float("nan")
    return float(np.sqrt(np.mean(res[sel] ** 2)) / max(np.sqrt(np.mean(res[~sel] ** 2)), 1e-300))


def conditions(data: fit.Data, params: dict[str, float], sim: fit.SimOut) -> dict[str, float]:
    """Residual RMS ratios in operating conditions (condition vs the rest of the record)."""
    res = data.y[:, 0] - sim.y[:, 0]
    keep = np.zeros(len(data), bool)
    keep[int(fit.BURN_IN_S * data.fs) :] = True
    out: dict[str, float] = {}
    for i, name in ((1, "phi1"), (2, "phi2")):
        v = data.filt[name][1]
        near = np.abs(v) < np.quantile(np.abs(v[keep]), 0.1)
        out[f"velocity_reversal_drive{i}"] = _ratio(res[keep], near[keep])
    traj = Trajectory(data.t, sim.states[:, :6], sim.names[:6])
    forces = cable_forces({k: params[k] for k in PARAMETER_NAMES}, traj)
    mean_f = np.mean(forces[keep], axis=0)
    for i in (0, 1):
        low = forces[:, i] < 0.15 * mean_f[i]
        out[f"tension_near_zero_cable{i + 1}"] = _ratio(res[keep], low[keep])
        out[f"fraction_tension_near_zero_cable{i + 1}"] = float(np.mean(low[keep]))
    amp = np.abs(data.y[:, 0])
    out["large_amplitude"] = _ratio(res[keep], (amp > np.quantile(amp[keep], 0.9))[keep])
    return out


def locate(
    data: fit.Data,
    base: Any,
    chosen: Any,
    ee_residuals: dict[str, np.ndarray],
    band: tuple[float, float],
) -> dict[str, object]:
    """Numbers that localize the baseline's residual (JSON-ready)."""
    sim = base.fit.sim
    sp = spectra(data, sim.y)
    f = sp["f"]
    inband = (f >= band[0]) & (f <= band[1])
    above = f > 1.2 * band[1]
    p_res = sp["residual_psd"]
    peak: dict[str, float] = {"f_hz": float("nan"), "prominence": float("nan")}
    if above.sum() > 5:
        k = int(np.argmax(p_res[above]))
        peak = {
            "f_hz": float(f[above][k]),
            "prominence": float(p_res[above][k] / max(np.median(p_res[above]), 1e-300)),
        }
    # phase of measured/simulated x_n against frequency: slope = -2 pi * delay
    w = np.where(inband, np.sqrt(sp["input_psd"]), 0.0)
    om = 2 * np.pi * f
    ph = sp["phase"]
    slope_delay = float(-np.sum(w * om * ph) / max(np.sum(w * om * om), 1e-300))
    fitted = -om * slope_delay
    ss_res = float(np.sum(w * (ph - fitted) ** 2))
    ss_tot = float(np.sum(w * (ph - np.average(ph, weights=w + 1e-300)) ** 2))
    win = windows(data, sim.y)
    ratio_t = win["residual_rms"] / np.maximum(win["signal_rms"], 1e-300)
    k = int(np.argmax(ratio_t)) if len(ratio_t) else 0
    finst = instantaneous_frequency(data)
    t_peak = float(win["t"][k]) if len(ratio_t) else float("nan")
    keep = slice(int(fit.BURN_IN_S * data.fs), None)
    eq_rms = {}
    for e, r in ee_residuals.items():
        eq_rms[e] = float(np.sqrt(np.mean(r[keep] ** 2)))
    # the equation residuals relative to the varying force in each equation (beam: its
    # known side; drives: the cable force)
    beam_scale = np.std(params_force(data, base.params))
    ee = fit.equation_error_system(data, base.params)
    ct = ee.cable_terms
    drive_scale = {
        f"drive{i}": np.std(
            base.params["k_L"] * ct[f"xi{i}/L{i}"] + base.params["b_L"] * ct[f"xid{i}/L{i}"]
        )
        for i in (1, 2)
    }
    ee_scale = {"beam": float(beam_scale), **{k: float(v) for k, v in drive_scale.items()}}
    return {
        "excited_band_hz": list(band),
        "equation_residual_rms": eq_rms,
        "equation_residual_scale": ee_scale,
        "time": {
            "worst_window_s": t_peak,
            "worst_window_ratio": float(ratio_t[k]) if len(ratio_t) else float("nan"),
            "median_window_ratio": float(np.median(ratio_t)) if len(ratio_t) else float("nan"),
            "sweep_frequency_there_hz": float(np.interp(t_peak, data.t, finst)),
        },
        "frequency": {
            "residual_power_in_band": float(np.sum(p_res[inband]) / max(np.sum(p_res), 1e-300)),
            "max_coherence_in_band": float(np.max(sp["coherence"][inband]))
            if inband.any()
            else float("nan"),
            "peak_above_band": peak,
            "phase_slope_delay_s": slope_delay,
            "phase_slope_r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan"),
        },
        "conditions": conditions(data, base.params, sim),
    }


def params_force(data: fit.Data, params: dict[str, float]) -> np.ndarray:
    """The beam equation's known side m x_n'' + b (x_n' - x') + k (x_n - x) (its scale)."""
    f = data.filt
    return (
        params["m"] * f["x_n"][2]
        + params["b"] * (f["x_n"][1] - f["x"][1])
        + params["k"] * (f["x_n"][0] - f["x"][0])
    )
