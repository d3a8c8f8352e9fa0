"""One record preparation for identification and diagnosis.

Both stages low-pass the measured motion (x_n, phi1, phi2, x) zero phase, take its first two
derivatives under that low-pass and subtract the drift below 0.3 Hz (Secs. 2.1.2-2.1.3).  Where
their needs differ is a `Preparation`, and each stage passes its own (`IDENTIFICATION`,
`DIAGNOSIS`):

* ``derivative``: ``"savgol"`` low-passes with a forward-backward Butterworth filter, then
  differentiates by Savitzky-Golay (`cabledamp.numerics.signals.derivatives`); ``"spectral"``
  applies one zero-phase low-pass in the frequency domain, the derivatives exact under it
  (`filtered_derivatives`).
* ``drift_order``: the order of the 0.3 Hz Butterworth high-pass (`remove_drift`).
* ``cutoff`` (Hz) of the low-pass, at most ``cutoff_fraction`` of the sampling rate when given
  (`filter_cutoff`).
* ``smooth_inputs``: whether the currents and the tip force are low-passed too.

scipy (through `cabledamp.numerics.signals`) is imported when a record is prepared, not with
the settings: ``cabledamp identify --help`` shows the default cutoff from here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

MOTION = ("x_n", "phi1", "phi2", "x")  # smoothed, with first and second derivatives
INPUTS = ("i1", "i2", "w")  # the currents and the tip force (zero when not recorded)


@dataclass(frozen=True)
class Preparation:
    """How a record is prepared: derivative method, drift filter order, low-pass cutoff."""

    derivative: Literal["savgol", "spectral"]
    drift_order: int
    cutoff: float  # Hz
    cutoff_fraction: float | None = None  # the cutoff at most this fraction of fs
    smooth_inputs: bool = False  # low-pass i1, i2, w at the cutoff as well


# identification's least squares (Eqs. (14)-(23)): the paper's Butterworth low-pass above the
# 30 Hz sweep with Savitzky-Golay derivatives, inputs filtered alike, a steep drift high-pass
IDENTIFICATION = Preparation(derivative="savgol", drift_order=4, cutoff=50.0, smooth_inputs=True)
# the discrepancy workflow: accelerations exact under one low-pass (the equation error reads
# them near the cutoff), raw inputs (they drive the simulation), the 2nd-order drift filter its
# thresholds were calibrated with
DIAGNOSIS = Preparation(derivative="spectral", drift_order=2, cutoff=60.0, cutoff_fraction=0.3)


def filter_cutoff(fs: float, how: Preparation) -> float:
    """The low-pass cutoff (Hz) for a record sampled at ``fs``."""
    if how.cutoff_fraction is None:
        return how.cutoff
    return min(how.cutoff, how.cutoff_fraction * fs)


def filtered_derivatives(
    y: np.ndarray, fs: float, cutoff: float, order: int = 4, nder: int = 2
) -> list[np.ndarray]:
    """[H y, H y', H y'', ...]: one zero-phase low-pass H, derivatives exact under it.

    The signal is extended evenly (no jump at the period boundary), transformed once, and
    multiplied by H(f) (jw)^k; H(f) = 1 / (1 + (f/cutoff)^(2 order)) is the magnitude of a
    forward-backward Butterworth filter.  Repeated differentiation of an already filtered
    signal would filter the acceleration twice and lose it near the cutoff.
    """
    y = np.asarray(y, float)
    n = len(y)
    ext = np.concatenate([y, y[::-1]])
    spec = np.fft.rfft(ext)
    f = np.fft.rfftfreq(2 * n, 1.0 / fs)
    h = 1.0 / (1.0 + (f / cutoff) ** (2 * order))
    jw = 2j * np.pi * f
    return [np.fft.irfft(spec * h * jw**k, 2 * n)[:n] for k in range(nder + 1)]


def prepare_signals(
    columns: Mapping[str, np.ndarray], fs: float, how: Preparation
) -> dict[str, np.ndarray]:
    """The motion smoothed with its derivatives (``x_n``, ``x_n_d``, ``x_n_dd``, ...) and the
    inputs ``i1``, ``i2``, ``w``, all on the record's samples."""
    from cabledamp.numerics import signals  # scipy: only when a record is prepared

    cutoff = filter_cutoff(fs, how)
    sig: dict[str, np.ndarray] = {}
    for name in MOTION:
        if how.derivative == "savgol":
            smooth, d1, d2 = signals.derivatives(columns[name], fs, cutoff)
        else:
            smooth, d1, d2 = filtered_derivatives(columns[name], fs, cutoff)
        sig[name], sig[name + "_d"], sig[name + "_dd"] = smooth, d1, d2
    n = len(columns["t"])
    for name in INPUTS:
        raw = np.asarray(columns[name] if name in columns else np.zeros(n), float)
        sig[name] = signals.lowpass(raw, fs, cutoff) if how.smooth_inputs else raw
    return sig


def remove_drift(y: np.ndarray, fs: float, how: Preparation) -> np.ndarray:
    """The drift below 0.3 Hz removed, zero phase, along axis 0 (``how.drift_order``)."""
    from cabledamp.numerics import signals

    return signals.remove_drift(y, fs, signals.DRIFT_CUTOFF, how.drift_order)
