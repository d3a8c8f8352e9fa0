"""The damping a closed-loop record shows and a model predicts: |x_n / w| as in Fig. 16.

The H1 estimate G_wx / G_ww (`control.sweep.h1_estimate`) of the tip position over the
measured tip force, from the record and from each model's closed-loop run driven by that same
force, on the samples after the lead-in, in the bins where the record's x_n is coherent with
the force.  Two numbers summarize it: the peak of |x_n/w| inside
the swept band (dB re 1 m/N, and where it lies) and its mean over 2-15 Hz, the band in which
the paper reads the damping off Fig. 16 (Sec. 4).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from cabledamp.control.sweep import h1_estimate
from cabledamp.diagnosis.loop_fit import LoopSimulator
from cabledamp.diagnosis.loop_record import LEAD_IN_S

if TYPE_CHECKING:
    from cabledamp.diagnosis.loop_workflow import LoopDiagnosis

SWEPT_BAND_HZ = (0.5, 20.0)  # the shaker sweep of Sec. 4
MEAN_BAND_HZ = (2.0, 15.0)
SEGMENT_S = 4.0  # Welch segments: 0.25 Hz resolution
MIN_COHERENCE = 0.8  # the record's bins compared


@dataclass(frozen=True)
class Damping:
    """|x_n/w| of one record or model: the curve in the swept band and its summary."""

    label: str
    f: np.ndarray  # Hz
    magnitude_db: np.ndarray  # dB re 1 m/N
    peak_db: float
    peak_hz: float
    mean_db: float  # over MEAN_BAND_HZ

    def as_json(self) -> dict[str, float]:
        """The summary for --json."""
        return {"peak_db": self.peak_db, "peak_hz": self.peak_hz, "mean_2_15_db": self.mean_db}


def damping(
    label: str, w: np.ndarray, x_n: np.ndarray, fs: float, skip: int, keep: np.ndarray | None = None
) -> Damping:
    """The H1 magnitude of x_n over w (samples from ``skip`` on) and its summary, on the swept
    band's bins where ``keep`` (default: all) is true."""
    nper = int(min(SEGMENT_S * fs, (len(w) - skip) // 4))
    est = h1_estimate(w[skip:], x_n[skip:], fs, nper)
    band = (est.f >= SWEPT_BAND_HZ[0]) & (est.f <= SWEPT_BAND_HZ[1])
    if keep is not None:
        band &= keep
    mag = 20 * np.log10(np.maximum(np.abs(est.H[band]), 1e-300))
    f = est.f[band]
    mean_sel = (f >= MEAN_BAND_HZ[0]) & (f <= MEAN_BAND_HZ[1])
    k = int(np.argmax(mag))
    return Damping(label, f, mag, float(mag[k]), float(f[k]), float(np.mean(mag[mean_sel])))


def coherent_bins(w: np.ndarray, x_n: np.ndarray, fs: float, skip: int) -> np.ndarray:
    """The bins where the record's x_n is coherent with w (`MIN_COHERENCE`): elsewhere its
    H1 is the tracker's noise over a force the sweep hardly put there."""
    nper = int(min(SEGMENT_S * fs, (len(w) - skip) // 4))
    return h1_estimate(w[skip:], x_n[skip:], fs, nper).coherence >= MIN_COHERENCE


def damping_curves(diag: LoopDiagnosis) -> list[Damping]:
    """|x_n/w| of the record, of the model before and after the added effects (the same
    controller, the measured force)."""
    rec = diag.record
    skip = int(round(LEAD_IN_S * rec.fs))
    xn = rec.raw["x_n"]
    keep = coherent_bins(rec.w, xn, rec.fs, skip)
    curves = [damping("record", rec.w, xn, rec.fs, skip, keep)]
    sim = LoopSimulator(diag.ctrl, rec)  # the models' x_n as recorded, not band-passed
    before = sim.channels(diag.baseline.params)[:, 0]
    curves.append(damping("model before", rec.w, before, rec.fs, skip, keep))
    added = " + ".join(diag.final.effects) or "nothing added"
    after = sim.channels(diag.final.params)[:, 0]
    curves.append(damping(f"model after ({added})", rec.w, after, rec.fs, skip, keep))
    return curves


def redesigned(diag: LoopDiagnosis) -> Damping:
    """The damping a controller designed for the corrected model (`design_embedded_controller`
    on the extended parameter set) is predicted to reach on that model, same force."""
    from cabledamp.control.embedded import design_embedded_controller

    rec = diag.record
    ctrl = design_embedded_controller(diag.parameters)
    out = LoopSimulator(ctrl, rec).channels(diag.final.params)
    skip = int(round(LEAD_IN_S * rec.fs))
    keep = coherent_bins(rec.w, rec.raw["x_n"], rec.fs, skip)
    return damping("re-designed controller, after", rec.w, out[:, 0], rec.fs, skip, keep)


def with_damping(diag: LoopDiagnosis, redesign: bool = False) -> LoopDiagnosis:
    """The diagnosis with |x_n/w| of the record and the models (`damping_curves`) and, with
    ``redesign``, of a controller re-designed for the corrected model (`redesigned`)."""
    curves = damping_curves(diag)
    if redesign:
        curves.append(redesigned(diag))
    return replace(diag, damping=tuple(curves))
