"""The simulation experiment of Sec. 3 (the dotted lines of Figs. 13, 14) and its estimate.

The nonlinear model, Eqs. (1)-(6), is driven by a sweep-cosine tip force (linear in frequency,
0.5-20 Hz, with raised-cosine fade-in and fade-out) with a controller in the loop; the recorded
tip position, with the laser tracker's noise added, gives the H1 estimate
H1 = G_wx / G_ww (`scipy.signal.csd`, `scipy.signal.welch`, Hann segments) and the coherence.

Uncertainty of the estimate.  With output noise n uncorrelated with w, conditionally on the
force actually applied (which matters for a sweep: each frequency is excited in a few segments
only), the H1 error per bin is sum_k X_k* N_k / sum_k |X_k|^2, of variance
G_nn / (n_d G_ww), n_d the number of Welch segments.  Estimating G_nn by (1 - gamma^2) G_xx
gives the relative standard error of the complex H1

    sigma_rel = sqrt((1 - gamma^2) / (gamma^2 n_d))

(Bendat & Piersol's normalized random error of H1).  For a sweep this bar is conservative:
the coherence deficit also holds the segment leakage of the non-stationary excitation, so
(1 - gamma^2) G_xx over-estimates the noise (on a known filter with 50 um-class noise, the
actual error is about 0.4 of sigma_rel; with the true G_nn the formula is exact, see
tests/test_sweep.py).  `SweepResult.agrees` compares against the linear response with
4 sigma_rel plus a stated allowance for the deterministic errors of the method (finite sweep
rate, segment leakage: 0.1-0.2 % measured noise-free on the stand's loops; 1 % allowed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal as sig

from cabledamp.control import closed_loop as cl
from cabledamp.control import design as cd
from cabledamp.control import frequency as fr
from cabledamp.control.embedded import EmbeddedController
from cabledamp.core.params import Params

SIGMA_XN = 1e-5  # m, laser-tracker noise on the recorded tip position


def sweep_cosine(
    t: np.ndarray,
    f0: float = 0.5,
    f1: float = 20.0,
    duration: float | None = None,
    amplitude: float = 1.0,
    fade: float = 0.25,
) -> np.ndarray:
    """A cos(2 pi (f0 t + (f1 - f0) t^2 / 2T)) on [0, T], faded in and out over ``fade`` s."""
    t = np.asarray(t, float)
    T = float(t[-1]) if duration is None else float(duration)
    w = amplitude * np.cos(2 * np.pi * (f0 * t + 0.5 * (f1 - f0) / T * t**2))
    env = np.ones_like(t)
    if fade > 0:
        a = np.clip(t / fade, 0, 1)
        b = np.clip((T - t) / fade, 0, 1)
        env = 0.5 * (1 - np.cos(np.pi * a)) * 0.5 * (1 - np.cos(np.pi * b))
    return np.where((t >= 0) & (t <= T), w * env, 0.0)


@dataclass(frozen=True)
class H1:
    """H1 estimate, coherence and relative standard error per frequency bin."""

    f: np.ndarray
    H: np.ndarray
    coherence: np.ndarray
    n_d: float
    rel_std: np.ndarray


def h1_estimate(w: np.ndarray, y: np.ndarray, fs: float, nperseg: int) -> H1:
    """H1 = G_wy / G_ww with Hann segments (50 % overlap), coherence and its error bar."""
    y = np.asarray(y, float) - np.mean(y)
    w = np.asarray(w, float)
    f, Gww = sig.welch(w, fs=fs, nperseg=nperseg)
    _, Gyy = sig.welch(y, fs=fs, nperseg=nperseg)
    _, Gwy = sig.csd(w, y, fs=fs, nperseg=nperseg)
    H = Gwy / np.where(Gww > 0, Gww, np.inf)
    coh = np.abs(Gwy) ** 2 / np.where(Gww * Gyy > 0, Gww * Gyy, np.inf)
    coh = np.clip(coh, 1e-12, 1.0)
    n_d = float((len(w) - nperseg) // (nperseg // 2) + 1)  # Welch's segment count
    rel = np.sqrt((1 - coh) / (coh * n_d))
    return H1(f, H, coh, n_d, rel)


@dataclass(frozen=True)
class SweepResult:
    """A simulated sweep experiment: the estimate beside the linear response, and the run."""

    name: str
    est: H1
    H_lin: np.ndarray  # linear response at est.f
    band: np.ndarray  # bins inside the compared band
    run: cl.LoopResult
    bias_allowance: float

    def errors(self) -> np.ndarray:
        """|H1 - H_lin| / |H_lin| in the band."""
        return np.abs(self.est.H[self.band] - self.H_lin[self.band]) / np.abs(self.H_lin[self.band])

    def tolerance(self) -> np.ndarray:
        """4 sigma_rel + the deterministic allowance, per bin of the band."""
        return 4.0 * self.est.rel_std[self.band] + self.bias_allowance

    def agrees(self) -> bool:
        """Every bin in the band within its tolerance."""
        return bool(np.all(self.errors() <= self.tolerance()))


def simulated_sweep(
    params: Params,
    loop: EmbeddedController | cd.Design,
    duration: float = 12.0,
    amplitude: float = 2.0,
    f0: float = 0.5,
    f1: float = 20.0,
    fs: float = 1000.0,
    nperseg: int | None = None,
    sigma_xn: float = SIGMA_XN,
    seed: int = 0,
    substeps: int = 4,
    band: tuple[float, float] | None = None,
    bias_allowance: float = 0.01,
) -> SweepResult:
    """Run the sweep with the loop on the nonlinear plant and estimate x_n/w.

    An `EmbeddedController` runs at its own T_s (fs is then 1/T_s), with the tracker noise
    also in the signal the controller sees; a `control_design.Design` runs as the ideal
    continuous feedback, recorded at fs.  The compared band defaults to the sweep's range with
    two bin widths cut at each end, where the excitation is faded, and only bins holding at
    least 1e-3 of the peak force spectrum.  The record runs on past the sweep with zero force
    (the response's tail) up to a whole number of Welch hops.
    """
    rng = np.random.default_rng(seed)
    if isinstance(loop, EmbeddedController):
        fs = 1.0 / loop.Ts
    nperseg = int(2 ** np.round(np.log2(fs))) if nperseg is None else nperseg
    # record = sweep + a quiet tail of at least 0.1 s, rounded up so that Welch's segments
    # (hop nperseg/2) cover it to the last sample: the sweep's end is never dropped
    hop = nperseg // 2
    n_min = int(round(duration * fs)) + 1 + int(np.ceil(0.1 * fs))
    n = nperseg + hop * int(np.ceil(max(n_min - nperseg, 0) / hop))
    noise = rng.normal(scale=sigma_xn, size=n)

    def w(tt: np.ndarray) -> np.ndarray:
        return sweep_cosine(tt, f0, f1, duration, amplitude)

    if isinstance(loop, EmbeddedController):
        meas = np.zeros((n, 3))
        meas[:, 0] = noise
        run = cl.simulate_embedded(params, loop, n, w, substeps=substeps, meas_noise=meas)
        name = f"embedded ({loop.info.design}, Ts = {loop.Ts * 1e3:g} ms)"
    else:
        run = cl.simulate_state_feedback(params, loop, n, 1.0 / fs, w, substeps=substeps)
        name = f"{loop.name} (continuous)"
    est = h1_estimate(run.w, run.x_n + noise, fs, nperseg)
    if isinstance(loop, EmbeddedController):
        H_lin = fr.sampled_loop_frf(loop, est.f)
    else:
        H_lin = fr.design_frf(loop, est.f)
    df = fs / nperseg
    lo, hi = band if band is not None else (f0 + 2 * df, f1 - 2 * df)
    _, Gww = sig.welch(run.w, fs=fs, nperseg=nperseg)
    excited = Gww >= 1e-3 * Gww.max()
    sel = (est.f >= lo) & (est.f <= hi) & excited
    return SweepResult(name, est, H_lin, sel, run, bias_allowance)
