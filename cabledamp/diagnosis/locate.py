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
from cabledamp.derivation.effects import FIT
from cabledamp.diagnosis import equation_error, outputs, record
from cabledamp.diagnosis.evidence import (
    FrequencyClues,
    Location,
    MeasurementFit,
    NoiseFloor,
    SpectralPeak,
    TimeClues,
    UnexplainedRest,
)
from cabledamp.numerics.record_prep import filtered_derivatives
from cabledamp.numerics.signals import white_level
from cabledamp.numerics.simulate import Trajectory, cable_forces

# A spectrum above this fraction of the sampling rate (the top 40 % of the range up to fs/2,
# where the stand hardly responds) is taken as the white part of its noise.
WHITE_FROM = 0.3
# The current sensors' noise is drawn from a fixed seed: a record's floor is the same on
# every run.
CURRENT_NOISE_SEED = 20221


def _nper(data: record.Data) -> int:
    return int(min(len(data) // 4, 4 * data.fs))


def spectra(data: record.Data, y_sim: np.ndarray) -> dict[str, np.ndarray]:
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


def windows(data: record.Data, y_sim: np.ndarray, seconds: float = 1.0) -> dict[str, np.ndarray]:
    """RMS of the x_n residual and of the measured x_n in consecutive windows."""
    n = int(round(seconds * data.fs))
    res = data.y[:, 0] - y_sim[:, 0]
    starts = np.arange(int(record.BURN_IN_S * data.fs), len(data) - n + 1, n)
    rms_res = np.array([np.sqrt(np.mean(res[a : a + n] ** 2)) for a in starts])
    rms_meas = np.array([np.std(data.y[a : a + n, 0]) for a in starts])
    return {"t": data.t[starts] + seconds / 2, "residual_rms": rms_res, "signal_rms": rms_meas}


def instantaneous_frequency(data: record.Data) -> np.ndarray:
    """Frequency of the varied current from its zero crossings (Hz, per sample)."""
    j = 0 if data.excited[0] else 1
    u = data.u[:, j] - np.median(data.u[:, j])
    u = filtered_derivatives(u, data.fs, record.filter_cutoff(data.fs), nder=0)[0]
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


def conditions(
    data: record.Data, params: dict[str, float], sim: outputs.SimOut
) -> dict[str, float]:
    """Residual RMS ratios in operating conditions (condition vs the rest of the record)."""
    res = data.y[:, 0] - sim.y[:, 0]
    keep = np.zeros(len(data), bool)
    keep[int(record.BURN_IN_S * data.fs) :] = True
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
    data: record.Data,
    base: Any,
    chosen: Any,
    ee_residuals: dict[str, np.ndarray],
    band: tuple[float, float],
) -> Location:
    """Numbers that localize the baseline's residual."""
    sim = base.fit.sim
    sp = spectra(data, sim.y)
    f = sp["f"]
    inband = (f >= band[0]) & (f <= band[1])
    above = f > 1.2 * band[1]
    p_res = sp["residual_psd"]
    peak = SpectralPeak()
    if above.sum() > 5:
        k = int(np.argmax(p_res[above]))
        peak = SpectralPeak(
            f_hz=float(f[above][k]),
            prominence=float(p_res[above][k] / max(np.median(p_res[above]), 1e-300)),
        )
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
    keep = slice(int(record.BURN_IN_S * data.fs), None)
    eq_rms = {}
    for e, r in ee_residuals.items():
        eq_rms[e] = float(np.sqrt(np.mean(r[keep] ** 2)))
    # the equation residuals relative to the varying force in each equation (beam: its
    # known side; drives: the cable force)
    beam_scale = np.std(params_force(data, base.params))
    ee = equation_error.equation_error_system(data, base.params)
    ct = ee.cable_terms
    drive_scale = {
        f"drive{i}": np.std(
            base.params["k_L"] * ct[f"xi{i}/L{i}"] + base.params["b_L"] * ct[f"xid{i}/L{i}"]
        )
        for i in (1, 2)
    }
    ee_scale = {"beam": float(beam_scale), **{k: float(v) for k, v in drive_scale.items()}}
    return Location(
        excited_band_hz=(float(band[0]), float(band[1])),
        equation_residual_rms=eq_rms,
        equation_residual_scale=ee_scale,
        time=TimeClues(
            worst_window_s=t_peak,
            worst_window_ratio=float(ratio_t[k]) if len(ratio_t) else float("nan"),
            median_window_ratio=float(np.median(ratio_t)) if len(ratio_t) else float("nan"),
            sweep_frequency_there_hz=float(np.interp(t_peak, data.t, finst)),
        ),
        frequency=FrequencyClues(
            residual_power_in_band=float(np.sum(p_res[inband]) / max(np.sum(p_res), 1e-300)),
            max_coherence_in_band=float(np.max(sp["coherence"][inband]))
            if inband.any()
            else float("nan"),
            peak_above_band=peak,
            phase_slope_delay_s=slope_delay,
            phase_slope_r2=1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan"),
        ),
        conditions=conditions(data, base.params, sim),
    )


def params_force(data: record.Data, params: dict[str, float]) -> np.ndarray:
    """The beam equation's known side m x_n'' + b (x_n' - x') + k (x_n - x) (its scale)."""
    f = data.filt
    return (
        params["m"] * f["x_n"][2]
        + params["b"] * (f["x_n"][1] - f["x"][1])
        + params["k"] * (f["x_n"][0] - f["x"][0])
    )


# --------------------------------------------------------------------------------------
# what noise alone leaves, and where an unexplained rest lives
# --------------------------------------------------------------------------------------

# The final model's gap is "clearly above" the record's noise floor when it exceeds this
# multiple of it.  Set from effect-free records of the calibration family
# (benchmarks/bench_diagnose.py --calibrate): the largest gap/floor ratio there, with margin.
UNEXPLAINED_RATIO = 2.0
# Where a cable slackens in the final model its drive is free there and integrates the current
# sensor's slowly drifting offset, which the record cannot tell from the excitation (both lie
# at the lowest frequencies of the currents) and the floor does not hold.  The limit for such
# a model, set from the slack records of the calibration family (right ones at up to 3.15
# times the floor, at 1.01-1.44 with the drift taken out of the generator: benchmarks/
# bench_free_drive.py), with margin.
FREE_DRIVE_RATIO = 4.0


def ratio_limit(effects: tuple[str, ...]) -> float:
    """The multiple of the floor above which a model's gap is unexplained: `FREE_DRIVE_RATIO`
    when an effect of the model can leave a drive free (`FitSpec.frees_drive`)."""
    frees = any(FIT[e].frees_drive for e in effects if e in FIT)
    return FREE_DRIVE_RATIO if frees else UNEXPLAINED_RATIO


def noise_floor(data: record.Data, final: Any, band: tuple[float, float]) -> NoiseFloor:
    """The held-out gap measurement noise alone would leave, from the record itself.

    Two parts: the tracker's white noise on x_n (its spectrum well above the excited band,
    where the stand hardly responds), and the model's response to the current sensor's white
    noise (the simulation is driven by the measured currents; their noise level from the same
    high-frequency part of their spectra): the final model simulated with that much extra
    noise on the currents.  The gap is compared with `ratio_limit` times the floor.
    """
    from cabledamp.diagnosis.scores import held_out_gap

    sig = float(np.std(data.y[data.test, 0]))
    var_x = white_level(data.raw["x_n"], data.fs, WHITE_FROM)
    sig_u = [np.sqrt(white_level(data.u[:, j], data.fs, WHITE_FROM)) for j in range(2)]
    var_resp = 0.0
    if final.fit is not None and max(sig_u) > 0:
        rng = np.random.default_rng(CURRENT_NOISE_SEED)
        noisy = record.Data(**{**data.__dict__})
        noisy.u = data.u + rng.standard_normal(data.u.shape) * np.array(sig_u)[None, :]
        try:
            sim = outputs.simulate_outputs(final.effects, final.params, noisy)
            d = sim.y[data.test, 0] - final.fit.sim.y[data.test, 0]
            var_resp = float(np.mean(d**2)) if np.all(np.isfinite(d)) else 0.0
        except outputs.NUMERICAL_ERRORS:
            var_resp = 0.0
    floor = float(np.sqrt(var_x + var_resp) / max(sig, 1e-30))
    limit = ratio_limit(tuple(final.effects))
    gap = held_out_gap(final.fit.sim.y, data) if final.fit is not None else float("nan")
    return NoiseFloor(
        tracker_noise_rms_m=float(np.sqrt(var_x)),
        current_noise_rms_a=(float(sig_u[0]), float(sig_u[1])),
        response_to_current_noise_rms_m=float(np.sqrt(var_resp)),
        gap_floor=floor,
        ratio_limit=limit,
        unexplained_above=limit * floor,
        final_gap_over_floor=gap / floor if floor > 0 else float("nan"),
    )


def equation_residuals(data: record.Data, final: Any) -> dict[str, np.ndarray]:
    """Equation-error residuals of Eq. (1) (beam, drive 1, drive 2) at the final model's
    parameters, from the measured, filtered states; dry friction and a current lag (to first
    order, M = k_t (i - T_a di/dt)) enter where the final model holds them."""
    p = final.params
    ee = equation_error.equation_error_system(data, p)
    theta = np.array([p[k] for k in ee.names])
    out = {e: ee.target[e] - ee.rows[e] @ theta for e in ee.rows}
    ct = ee.cable_terms
    if "coulomb_friction" in final.effects:
        out["drive1"] = out["drive1"] + p["tau_c1"] * ct["sign1"] / p["r_1"]
        out["drive2"] = out["drive2"] - p["tau_c2"] * ct["sign2"] / p["r_2"]
    if "actuator_lag" in final.effects:
        out["drive1"] = out["drive1"] - p["k_t1"] * p["T_a1"] * ct["di1"] / p["r_1"]
        out["drive2"] = out["drive2"] + p["k_t2"] * p["T_a2"] * ct["di2"] / p["r_2"]
    return out


def _coherent_rms(res: np.ndarray, data: record.Data, band: tuple[float, float]) -> float:
    """RMS of the part of a residual coherent with the varied currents inside the band."""
    nper = _nper(data)
    f, p_res = welch(res, fs=data.fs, nperseg=nper)
    coh = np.zeros_like(f)
    for j in range(2):
        if data.excited[j]:
            _, c = coherence(res, data.u[:, j], fs=data.fs, nperseg=nper)
            coh = np.maximum(coh, c)
    sel = (f >= band[0]) & (f <= band[1])
    df = float(f[1] - f[0])
    return float(np.sqrt(np.sum(coh[sel] * p_res[sel]) * df))


def unexplained_rest(
    data: record.Data, final: Any, band: tuple[float, float], noise: NoiseFloor
) -> UnexplainedRest:
    """Where the final model's rest lives: which equation (beam, drive 1, drive 2, or the
    x_n measurement), which frequencies, which operating condition."""
    keep = slice(int(record.BURN_IN_S * data.fs), None)
    res_eq = equation_residuals(data, final)
    ee = equation_error.equation_error_system(data, final.params)
    ct = ee.cable_terms
    p = final.params
    scale = {"beam": float(np.std(params_force(data, p)[keep]))}
    for i in (1, 2):
        force = p["k_L"] * ct[f"xi{i}/L{i}"] + p["b_L"] * ct[f"xid{i}/L{i}"]
        scale[f"drive{i}"] = float(np.std(force[keep]))
    eq_score = {
        e: _coherent_rms(r[keep], data, band) / max(scale[e], 1e-30) for e, r in res_eq.items()
    }
    # the x_n measurement: part of the output residual that a gain, an offset and a
    # quadratic term of the simulated x_n explain
    y_sim = final.fit.sim.y[:, 0]
    res = data.y[:, 0] - y_sim
    a = np.column_stack([y_sim, y_sim**2 - np.mean(y_sim**2), np.ones_like(y_sim)])
    coef, *_ = np.linalg.lstsq(a[data.train], res[data.train], rcond=None)
    explained = 1.0 - float(np.var(res[data.test] - a[data.test] @ coef)) / max(
        float(np.var(res[data.test])), 1e-300
    )
    where = max(eq_score, key=lambda e: eq_score[e])
    if explained > 0.5:
        where = "x_n measurement"
    # frequencies: where the residual spectrum stands above its own level far above the band
    f, p_res = welch(res, fs=data.fs, nperseg=_nper(data))
    white = f >= WHITE_FROM * data.fs
    floor_psd = float(np.median(p_res[white])) if np.any(white) else 0
    excess = p_res / max(floor_psd, 1e-300)
    sel = (f > 0.3) & (excess > 10.0)
    bands: list[list[float]] = []
    for fk in f[sel]:
        if bands and fk - bands[-1][1] <= 2 * (f[1] - f[0]):
            bands[-1][1] = float(fk)
        else:
            bands.append([float(fk), float(fk)])
    power = [
        float(np.sum(p_res[(f >= lo) & (f <= hi)])) for lo, hi in bands
    ]  # rank the bands by residual power
    top = tuple((bands[k][0], bands[k][1]) for k in np.argsort(power)[::-1][:3])
    cond = conditions(data, {k: final.params[k] for k in PARAMETER_NAMES}, final.fit.sim)
    hot = {k: v for k, v in cond.items() if not k.startswith("fraction") and v > 1.5}
    peak_f = float(f[sel][np.argmax(p_res[sel])]) if sel.any() else float("nan")
    return UnexplainedRest(
        equation=where,
        equation_coherent_residual_over_scale=eq_score,
        measurement_gain_offset_quadratic_explains=explained,
        measurement_fit=MeasurementFit(gain=float(coef[0]), quadratic=float(coef[1])),
        frequency_bands_hz=top,
        peak_frequency_hz=peak_f,
        conditions=hot,
        gap_over_floor=noise.final_gap_over_floor,
    )
