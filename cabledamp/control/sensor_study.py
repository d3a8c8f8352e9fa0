"""The embedded controller with the stand's real sensors: quantized, noisy readings (Sec. 4).

Every run is the nonlinear loop (`closed_loop.simulate_embedded`: Eqs. (1)-(6), the I/O delay)
with the readings of `cabledamp.core.sensors.Sensors` -- white noise added, then rounded to
the encoders' counts and the tracker's steps, a fixed seed -- and measures what a drive
engineer looks at: the current noise at rest (std and the largest change between two samples),
false faults at rest and in a sine at the beam's resonance, the damping at 5 Hz, the resonance
and 15 Hz, how soon a stuck encoder is flagged, and what a tracker dropout in motion does to
the currents.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cabledamp.control import closed_loop as cl
from cabledamp.control.embedded import EmbeddedController
from cabledamp.control.frequency import beam_frf, beam_resonance_hz
from cabledamp.core.params import Params
from cabledamp.core.sensors import Sensors, quantize

SETTLE_S = 1.0  # s of a sine run before its amplitude is measured


@dataclass(frozen=True)
class Run:
    """One quantized run: the currents at the drives and the faults counted."""

    t: np.ndarray
    u: np.ndarray  # N x 2, A
    x_n: np.ndarray  # the true tip position, m
    faults: np.ndarray  # faulty samples counted so far, per sample
    phi: np.ndarray  # the true drive angles (N x 2), rad
    stuck: np.ndarray  # samples with an encoder left out as stuck so far, per sample

    @property
    def max_step_a(self) -> float:
        """The largest change of a current between two samples [A]."""
        return float(np.abs(np.diff(self.u, axis=0)).max())

    @property
    def n_faults(self) -> int:
        """Samples flagged faulty, or with an encoder taken as stuck."""
        return int(self.faults[-1] + self.stuck[-1])


def run(
    params: Params,
    ctrl: EmbeddedController,
    seconds: float,
    force: float = 0.0,
    f_hz: float | None = None,
    seed: int = 0,
    override: tuple[np.ndarray, np.ndarray] | None = None,
) -> Run:
    """The loop for ``seconds`` with a tip force ``force`` sin(2 pi f t) (default: at the
    beam's resonance), readings through the stand's sensors."""
    sensors = Sensors.of(params)
    n = int(round(seconds / ctrl.Ts))
    f = beam_resonance_hz(params) if f_hz is None else f_hz

    def w(t: np.ndarray) -> np.ndarray:
        return force * np.sin(2 * np.pi * f * t)

    res = cl.simulate_embedded(
        params,
        ctrl,
        n,
        w,
        meas_noise=sensors.noise_samples(n, seed),
        meas_steps=sensors.steps,
        meas_override=override,
    )
    faults = res.s[:, ctrl.s_names.index("n_faults")]
    stuck = res.s[:, ctrl.s_names.index("n_stuck")]
    phi = np.column_stack([res.traj["phi1"], res.traj["phi2"]])
    return Run(res.t, res.u, res.x_n, faults, phi, stuck)


@dataclass(frozen=True)
class RestNoise:
    """The currents at rest with the sensors' noise and quantization."""

    std_a: tuple[float, float]
    max_step_a: float
    faults: int


def rest_noise(params: Params, ctrl: EmbeddedController, seconds: float = 4.0) -> RestNoise:
    """Current std and largest step at rest, after the first second (start-up)."""
    r = run(params, ctrl, seconds)
    late = r.t >= 1.0
    u = r.u[late]
    std = np.std(u, axis=0)
    step = float(np.abs(np.diff(u, axis=0)).max())
    return RestNoise((float(std[0]), float(std[1])), step, r.n_faults)


def reduction_db(
    params: Params, ctrl: EmbeddedController, f_hz: float, force: float = 2.0, seconds: float = 3.0
) -> tuple[float, int]:
    """20 log10 of the beam alone's |x_n/w| over the loop's at f_hz (a sine of ``force``), and
    the faults flagged in the run."""
    r = run(params, ctrl, seconds, force, f_hz)
    amp = abs(cl.sine_response(r.t, r.x_n, f_hz, SETTLE_S)) / force
    beam = abs(beam_frf(params, np.array([f_hz]))[0])
    return float(20 * np.log10(beam / amp)), r.n_faults


def _held(params: Params, r: Run, channel: int, k0: int, samples: int, value: float) -> tuple:
    """Override of one channel of y from sample k0 on for ``samples`` samples."""
    vals, mask = np.zeros((len(r.t), 4)), np.zeros((len(r.t), 4))
    vals[k0 : k0 + samples, channel] = value
    mask[k0 : k0 + samples, channel] = 1.0
    return vals, mask


@dataclass(frozen=True)
class StuckEncoder:
    """An encoder reading held from a moment on, the stand moving."""

    drive: int
    flagged_after_s: float  # from the hold to the first flagged sample (inf: never)
    live_counts_0_3s: float  # counts the live encoder travelled in 0.3 s after the hold
    max_step_a: float


def stuck_encoder(
    params: Params, ctrl: EmbeddedController, drive: int, force: float = 2.0
) -> StuckEncoder:
    """Drive ``drive``'s reading held at its value of t = 1.5 s (a sine at the resonance)."""
    seconds, t0 = 2.5, 1.5
    free = run(params, ctrl, seconds, force)
    k0 = int(round(t0 / ctrl.Ts))
    step = Sensors.of(params).phi_steps[drive - 1]
    held = quantize(free.phi[k0 - 1, drive - 1 : drive], step)[0]
    over = _held(params, free, drive, k0, len(free.t) - k0, float(held))
    r = run(params, ctrl, seconds, force, override=over)
    flagged = np.nonzero(np.diff(r.faults[k0 - 1 :] + r.stuck[k0 - 1 :]) > 0)[0]
    after = float(flagged[0] * ctrl.Ts) if flagged.size else float("inf")
    span = free.phi[k0 : k0 + int(0.3 / ctrl.Ts), drive - 1]
    counts = float((span.max() - span.min()) / step) if step > 0 else float("inf")
    return StuckEncoder(drive, after, counts, r.max_step_a)


@dataclass(frozen=True)
class Dropout:
    """A tracker dropout (NaN) in motion against the same run without it."""

    samples: int
    max_step_a: float  # largest change of a current between samples, whole run
    ref_max_step_a: float  # the same without the dropout
    off_after_1s_a: float  # largest |u - u without the dropout| from 1 s after its end on


def dropout(
    params: Params, ctrl: EmbeddedController, samples: int = 50, force: float = 2.0
) -> Dropout:
    """x_n NaN for ``samples`` samples from t = 1.5 s, a sine at the resonance."""
    seconds, t0 = 3.5, 1.5
    ref = run(params, ctrl, seconds, force)
    k0 = int(round(t0 / ctrl.Ts))
    r = run(params, ctrl, seconds, force, override=_held(params, ref, 0, k0, samples, np.nan))
    late = ref.t >= t0 + samples * ctrl.Ts + 1.0
    off = float(np.abs(r.u[late] - ref.u[late]).max())
    return Dropout(samples, r.max_step_a, ref.max_step_a, off)
