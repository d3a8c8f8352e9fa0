"""Signal processing for identification: zero-phase filtering, derivatives, drift removal.

As in Secs. 2.1.2-2.1.3: "numeric time derivative is amended with non-causal zero-phase low
pass data filtering" and "system drift at low frequencies (less than 0.3 Hz) is subtracted".

* `lowpass` / `highpass` / `remove_drift`: Butterworth filters run forward and backward
  (``scipy.signal.sosfiltfilt``: zero phase, the magnitude squared).
* `derivatives`: low-pass, then Savitzky-Golay derivatives (``scipy.signal.savgol_filter``,
  7-sample window, 4th-order polynomial: also zero phase; relative error below 3e-4 at 30 Hz
  and 1 kHz sampling).
* `excitation_db`: how far a signal stands out of its own white-noise floor inside a band,
  to refuse records that do not excite what must be identified.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, savgol_filter, sosfiltfilt

DRIFT_CUTOFF = 0.3  # Hz, the paper's drift limit
SAVGOL_WINDOW = 7
SAVGOL_ORDER = 4


def lowpass(signal: np.ndarray, fs: float, cutoff: float, order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth low-pass (forward-backward) of a 1-D signal or of columns."""
    if cutoff >= 0.5 * fs:
        return np.asarray(signal, float).copy()
    sos = butter(order, cutoff, btype="low", fs=fs, output="sos")
    return sosfiltfilt(sos, np.asarray(signal, float), axis=0)


def highpass(signal: np.ndarray, fs: float, cutoff: float, order: int = 2) -> np.ndarray:
    """Zero-phase Butterworth high-pass (forward-backward) of a 1-D signal or of columns."""
    sos = butter(order, cutoff, btype="high", fs=fs, output="sos")
    x = np.asarray(signal, float)
    mean = x.mean(axis=0)
    return sosfiltfilt(sos, x - mean, axis=0)


def remove_drift(
    signal: np.ndarray, fs: float, cutoff: float = DRIFT_CUTOFF, order: int = 4
) -> np.ndarray:
    """Subtract the content below ``cutoff`` (the paper's 0.3 Hz drift), zero phase, along
    axis 0; 4th order for the identification, the discrepancy workflow uses 2nd order."""
    return highpass(signal, fs, cutoff, order=order)


def delayed(signal: np.ndarray, delay: float, fs: float) -> np.ndarray:
    """signal(t - delay) along axis 0 of a uniformly sampled signal, by linear interpolation
    between samples (held at the first sample before the start); fractional delays allowed."""
    a = np.asarray(signal, float)
    k = delay * fs
    i = int(np.floor(k))
    frac = k - i
    n = len(a)
    idx0 = np.clip(np.arange(n) - i, 0, n - 1)
    idx1 = np.clip(np.arange(n) - i - 1, 0, n - 1)
    with np.errstate(invalid="ignore", over="ignore"):
        return (1 - frac) * a[idx0] + frac * a[idx1]


def derivative(signal: np.ndarray, fs: float, order: int = 1) -> np.ndarray:
    """Savitzky-Golay derivative of the given order (zero phase, no extra smoothing)."""
    return savgol_filter(
        np.asarray(signal, float), SAVGOL_WINDOW, SAVGOL_ORDER, deriv=order, delta=1.0 / fs, axis=0
    )


def derivatives(
    signal: np.ndarray, fs: float, cutoff: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(s, s', s''): the zero-phase low-passed signal and its first two derivatives."""
    smooth = lowpass(signal, fs, cutoff)
    return smooth, derivative(smooth, fs, 1), derivative(smooth, fs, 2)


def band_power_density(signal: np.ndarray, fs: float, band: tuple[float, float]) -> float:
    """Mean periodogram of the (mean-free) signal inside ``band`` [Hz], in unit^2/Hz."""
    x = np.asarray(signal, float) - float(np.mean(signal))
    spec = np.abs(np.fft.rfft(x * np.hanning(len(x)))) ** 2 / (fs * len(x) * 0.375)
    f = np.fft.rfftfreq(len(x), 1.0 / fs)
    sel = (f >= band[0]) & (f <= band[1])
    return float(spec[sel].mean()) if sel.any() else 0.0


def excitation_db(
    signal: np.ndarray, fs: float, band: tuple[float, float], floor: float = 1e-30
) -> float:
    """Power density inside ``band`` over that above it (the noise floor), in dB.

    White noise gives about 0 dB; a sweep through the band tens of dB.  A signal that is exactly
    constant gives -inf.
    """
    inside = band_power_density(signal, fs, band)
    above = band_power_density(signal, fs, (min(2.0 * band[1], 0.4 * fs), 0.5 * fs))
    if inside <= floor:
        return float("-inf")
    return float(10.0 * np.log10(inside / max(above, floor)))


def white_level(signal: np.ndarray, fs: float, from_fraction: float = 0.3) -> float:
    """Variance of the white part of a signal: the median of its spectrum above
    ``from_fraction`` of the sampling rate (robust against a peak there), times the bandwidth."""
    from scipy.signal import welch

    x = np.asarray(signal, float) - float(np.mean(signal))
    f, p = welch(x, fs=fs, nperseg=int(min(len(x) // 8, 1024)))
    sel = f >= from_fraction * fs
    return float(np.median(p[sel]) * fs / 2.0) if sel.any() else 0.0


def nrmse(simulated: np.ndarray, measured: np.ndarray, scale_floor: float | None = None) -> float:
    """RMS of (simulated - measured) over the RMS of the measured signal about its mean.

    A constant measured signal gives inf; with ``scale_floor`` the RMS is divided by at least
    that instead (so a constant signal simulated exactly gives 0).
    """
    meas = np.asarray(measured, float)
    scale = float(np.sqrt(np.mean((meas - meas.mean()) ** 2)))
    err = float(np.sqrt(np.mean((np.asarray(simulated, float) - meas) ** 2)))
    if scale_floor is not None:
        return err / max(scale, scale_floor)
    return err / scale if scale > 0 else float("inf")


def magnitude_spectrum(
    signal: np.ndarray, fs: float, window: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """(f, |X(f)|): one-sided amplitude spectrum (Hann-windowed, amplitude-corrected)."""
    x = np.asarray(signal, float) - float(np.mean(signal))
    w = np.hanning(len(x)) if window else np.ones(len(x))
    amp = 2.0 * np.abs(np.fft.rfft(x * w)) / w.sum()
    return np.fft.rfftfreq(len(x), 1.0 / fs), amp
