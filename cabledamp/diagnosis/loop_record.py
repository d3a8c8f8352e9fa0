"""A closed-loop record (the Sec. 4 shaker test with the controller running) prepared for fits.

The model is run in closed loop from the measured tip force, so every sensor is an output to
explain: x_n, phi1, phi2 and the currents the controller computed from them.  Each channel is
compared inside the band the shaker excites, `COMPARED_FROM_HZ`-`COMPARED_UP_TO_HZ`: the drift
(below 0.3 Hz, Sec. 2.1.2) and the offsets below it, the sensor noise above it, filtered out
zero phase from record and simulation alike; the samples after the lead-in are cut into
alternately for training and held out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cabledamp.core.errors import InputError
from cabledamp.numerics.signals import white_level

CHANNELS = ("x_n", "phi1", "phi2", "i1", "i2")  # compared, in this order
NEEDED = ("t", "i1", "i2", "phi1", "phi2", "x_n", "w")
SAMPLE_TIME_RTOL = 1e-3  # the record's sampling may differ this much from the controller's
LEAD_IN_S = 0.5  # never scored: the controller takes its references and settles
TAIL_S = 1.5  # nor the end, where the band filter's edge transients sit
MIN_DURATION_S = 8.0
# the drift (below 0.3 Hz) moves the currents through the loop (the controller sees the
# tracker's drift), so the compared band starts above it, inside the 0.5-20 Hz sweep
COMPARED_FROM_HZ = 1.0
COMPARED_UP_TO_HZ = 50.0  # above the 20 Hz sweep and its harmonics; the rest is sensor noise
WHITE_FROM = 0.3  # the white noise level from the spectrum above this fraction of fs


@dataclass(frozen=True)
class LoopRecord:
    """The record's channels, excitation, split and white-noise levels."""

    t: np.ndarray
    fs: float
    measured: np.ndarray  # N x 5, CHANNELS, as compared
    raw: dict[str, np.ndarray]
    w: np.ndarray  # N measured tip force, N
    x: np.ndarray  # N measured cart position, m (what the controller saw)
    train: np.ndarray  # bool mask
    test: np.ndarray  # bool mask
    white_rms: np.ndarray  # 5, each channel's white noise (its spectrum above WHITE_FROM fs)
    source: str

    def __len__(self) -> int:
        return len(self.t)

    def scale(self) -> np.ndarray:
        """RMS of each measured channel on the held-out samples."""
        return np.sqrt(np.mean(self.measured[self.test] ** 2, axis=0))


def compared(y: np.ndarray, fs: float) -> np.ndarray:
    """Channels (N x k) as compared: the band `COMPARED_FROM_HZ`-`COMPARED_UP_TO_HZ` (zero
    phase, 4th-order Butterworth edges; the noise is removed first, so that the high-pass
    starts from a smooth signal at the record's ends)."""
    from cabledamp.numerics.signals import highpass, lowpass

    top = min(COMPARED_UP_TO_HZ, 0.4 * fs)
    return highpass(lowpass(y, fs, top), fs, COMPARED_FROM_HZ, order=4)


def check_loop_record(columns: dict[str, np.ndarray], Ts: float, source: str) -> None:
    """Refuse a record the closed-loop comparison cannot use (raises InputError)."""
    for name in NEEDED:
        if name not in columns:
            what = "the measured tip force" if name == "w" else "this channel"
            raise InputError(
                source, name, f"a closed-loop record needs {what}; record it as column '{name}'"
            )
    t = np.asarray(columns["t"], float)
    dt = float(np.median(np.diff(t)))
    if abs(dt - Ts) > SAMPLE_TIME_RTOL * Ts:
        raise InputError(
            source,
            "t",
            f"sampled every {dt * 1e3:.4g} ms, but the controller runs at Ts = {Ts * 1e3:g} ms; "
            "record at the controller's sample time",
        )
    if float(t[-1] - t[0]) < MIN_DURATION_S:
        raise InputError(source, "t", f"record too short; record >= {MIN_DURATION_S:g} s")
    if float(np.std(columns["w"])) <= 0.0:
        raise InputError(source, "w", "the tip force is constant; excite the tip (a shaker)")


def prepare_loop_record(
    columns: dict[str, np.ndarray], Ts: float, source: str, n_blocks: int = 8
) -> LoopRecord:
    """Check and prepare a closed-loop record (the record format's columns)."""
    check_loop_record(columns, Ts, source)
    raw = {k: np.asarray(v, float) for k, v in columns.items()}
    t = raw["t"]
    fs = 1.0 / Ts
    n = len(t)
    measured = compared(np.column_stack([raw[c] for c in CHANNELS]), fs)
    start = int(round(LEAD_IN_S * fs))
    edges = np.linspace(start, n - int(round(TAIL_S * fs)), n_blocks + 1).astype(int)
    train = np.zeros(n, bool)
    test = np.zeros(n, bool)
    for j in range(n_blocks):
        (train if j % 2 == 0 else test)[edges[j] : edges[j + 1]] = True
    white = np.array([np.sqrt(white_level(raw[c], fs, WHITE_FROM)) for c in CHANNELS])
    x = raw.get("x", np.zeros(n))
    return LoopRecord(t, fs, measured, raw, raw["w"], x, train, test, white, source)
