"""A record prepared for the discrepancy workflow: inputs, drift-free outputs, blocks.

The record is cut into contiguous blocks after a burn-in, alternately training and held out;
the measured x_n, phi1, phi2 have the drift below 0.3 Hz removed (Sec. 2.1.2), and the signals
the equation-error regression needs are low-passed once with their derivatives exact under the
same filter: the record preparation shared with identification, with the workflow's settings
(`cabledamp.numerics.record_prep.DIAGNOSIS`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from cabledamp.numerics import record_prep
from cabledamp.numerics.record_prep import DIAGNOSIS
from cabledamp.numerics.signals import DRIFT_CUTOFF

DRIFT_CUTOFF_HZ = DRIFT_CUTOFF  # the paper subtracts drift below 0.3 Hz (Sec. 2.1.2)
BURN_IN_S = 0.5  # samples after the start of the simulation that are never scored
# the low-pass under which the derivatives are taken: DIAGNOSIS.cutoff, or
# DIAGNOSIS.cutoff_fraction of the sampling rate when that is lower (below the Nyquist frequency)
FILTER_CUTOFF_HZ = DIAGNOSIS.cutoff
# a drive counts as excited when its current varies by more than this fraction of the more
# varied one's (the other drive then only holds its preload)
EXCITED_FRACTION = 0.1


def remove_drift(y: np.ndarray, fs: float) -> np.ndarray:
    """The record's drift (below 0.3 Hz) removed, zero phase, along axis 0 (2nd order)."""
    return record_prep.remove_drift(y, fs, DIAGNOSIS)


@dataclass
class Data:
    """A record prepared for fitting: inputs, drift-free outputs, split and initial state."""

    t: np.ndarray
    fs: float
    u: np.ndarray  # N x 2 measured currents
    d: np.ndarray  # N x 3 cart position, cart velocity, tip force
    y: np.ndarray  # N x 3 measured x_n, phi1, phi2, drift removed
    raw: dict[str, np.ndarray]
    train: np.ndarray  # bool mask
    test: np.ndarray  # bool mask
    blocks: list[tuple[int, int, str]]
    pos0: np.ndarray  # x_n, phi1, phi2 at the start (smoothed)
    vel0: np.ndarray  # their rates at the start
    excited: tuple[bool, bool]  # is drive i's current varied?
    filt: dict[str, list[np.ndarray]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t)


def filter_cutoff(fs: float) -> float:
    """The derivative filter's cutoff (Hz) for a record sampled at ``fs``."""
    return record_prep.filter_cutoff(fs, DIAGNOSIS)


def split_blocks(n: int, fs: float, n_blocks: int = 8) -> list[tuple[int, int, str]]:
    """Contiguous blocks after the burn-in, alternately training and held out."""
    start = int(round(BURN_IN_S * fs))
    edges = np.linspace(start, n, n_blocks + 1).astype(int)
    return [
        (int(edges[j]), int(edges[j + 1]), "train" if j % 2 == 0 else "test")
        for j in range(n_blocks)
    ]


def prepare(
    columns: dict[str, np.ndarray], n_blocks: int = 8, cutoff: float = FILTER_CUTOFF_HZ
) -> Data:
    """Prepare a record (the record format's columns) for the fits of the workflow."""
    t = np.asarray(columns["t"], float)
    fs = 1.0 / float(t[1] - t[0])
    n = len(t)
    sig = record_prep.prepare_signals(columns, fs, replace(DIAGNOSIS, cutoff=cutoff))
    filt = {name: [sig[name], sig[name + "_d"], sig[name + "_dd"]] for name in record_prep.MOTION}
    u = np.column_stack([sig["i1"], sig["i2"]])
    d = np.column_stack([columns["x"], filt["x"][1], sig["w"]])
    y = np.column_stack([columns["x_n"], columns["phi1"], columns["phi2"]])
    y = remove_drift(y, fs)
    blocks = split_blocks(n, fs, n_blocks)
    train = np.zeros(n, bool)
    test = np.zeros(n, bool)
    for a, b, kind in blocks:
        (train if kind == "train" else test)[a:b] = True
    pos0 = np.array([filt[c][0][0] for c in ("x_n", "phi1", "phi2")])
    vel0 = np.array([filt[c][1][0] for c in ("x_n", "phi1", "phi2")])
    spread = [float(np.std(u[:, j] - np.mean(u[:, j]))) for j in range(2)]
    top = max(spread) if max(spread) > 0 else 1.0
    excited = (spread[0] > EXCITED_FRACTION * top, spread[1] > EXCITED_FRACTION * top)
    raw = {k: np.asarray(v, float) for k, v in columns.items()}
    return Data(t, fs, u, d, y, raw, train, test, blocks, pos0, vel0, excited, filt)
