"""The closed-loop test of Sec. 4: the embedded controller running, a shaker at the beam tip.

A sweep-cosine tip force 0.5 -> 20 Hz (Sec. 4, Fig. 16) after a lead-in at rest, while the
controller runs at T_s with its I/O delay on the nonlinear model (any effects of the parameter
set, `derivation.effects.build_model`).  The controller sees the sensors as a stand's controller
does (`cabledamp.core.sensors.Sensors` of the parameter set): tracker noise and drift on x_n and
x, encoder noise, and every reading rounded to its sensor's step -- and the record holds what
was measured: the currents as applied (with the current sensor's noise), the same encoder and
tracker readings, and the force sensor's w.  The noise and drift scale with ``noise``; the steps
are the sensors' own for ``noise > 0`` and continuous for ``noise = 0``.  Columns: the record
format's ``t, i1, i2, phi1, phi2, x, x_n, w``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import chirp

from cabledamp.control.embedded import EmbeddedController
from cabledamp.control.embedded_loop import MeasurementChanges, embedded_loop
from cabledamp.core.errors import InputError
from cabledamp.core.params import Params
from cabledamp.core.sensors import Sensors
from cabledamp.derivation.effects import build_model
from cabledamp.numerics.experiments import (
    CURRENT_DRIFT,
    CURRENT_NOISE,
    TRACKER_DRIFT,
    drift,
)
from cabledamp.numerics.simulate import Trajectory, measured_x_n

FORCE_NOISE = 5e-3  # N RMS, the force sensor at the tip (at noise = 1)


@dataclass(frozen=True)
class ShakerTest:
    """The excitation: a sweep-cosine tip force after ``lead_in`` seconds at rest."""

    duration: float = 24.0  # s, the whole record
    amplitude: float = 1.5  # N
    f0: float = 0.5  # Hz (Sec. 4)
    f1: float = 20.0  # Hz (Sec. 4)
    lead_in: float = 1.0  # s at rest while the controller takes its references

    def check(self, source: str = "simulate-experiment") -> None:
        """Refuse an excitation that cannot be run (InputError)."""
        if not (math.isfinite(self.amplitude) and self.amplitude > 0):
            raise InputError(source, "amplitude", "must be a positive tip force in N")
        if not (math.isfinite(self.duration) and self.duration > self.lead_in + 2.0):
            raise InputError(
                source, "duration", f"must exceed the {self.lead_in:g} s lead-in by 2 s or more"
            )

    def force(self, t: np.ndarray) -> np.ndarray:
        """w(t): zero during the lead-in, then the sweep (a half-cosine ramp over 0.2 s)."""
        tt = np.asarray(t, float) - self.lead_in
        span = self.duration - self.lead_in
        sweep = chirp(np.maximum(tt, 0.0), self.f0, span, self.f1, method="logarithmic")
        ramp = 0.5 - 0.5 * np.cos(np.pi * np.clip(tt / 0.2, 0.0, 1.0))
        return np.where(tt > 0, self.amplitude * ramp * sweep, 0.0)


def _read(noisy: np.ndarray, step: float) -> np.ndarray:
    """A reading as the loop rounds it (`embedded_loop`: floor(v / q + 1/2) q; 0: continuous)."""
    return noisy if step <= 0.0 else np.floor(noisy / step + 0.5) * step


def shaker_experiment(
    params: Params,
    ctrl: EmbeddedController,
    test: ShakerTest = ShakerTest(),
    noise: float = 1.0,
    seed: int = 0,
    io_delay: int | None = None,
) -> dict[str, np.ndarray]:
    """The record of the closed-loop shaker test on the model of ``params`` with ``ctrl``."""
    test.check()
    if not (math.isfinite(noise) and noise >= 0):
        raise InputError("simulate-experiment", "noise", "must be a non-negative scale (0 = clean)")
    model = build_model(params)
    Ts = float(ctrl.Ts)
    n = int(round(test.duration / Ts)) + 1
    t = np.arange(n) * Ts
    rng = np.random.default_rng(seed)
    sensors = Sensors.of(params)
    steps = sensors.steps if noise > 0 else (0.0, 0.0, 0.0)

    def tracker() -> np.ndarray:
        return noise * (sensors.sigma_xn * rng.standard_normal(n) + drift(t, TRACKER_DRIFT, rng))

    seen = np.column_stack(  # tracker and encoder noise, before the readings' rounding
        [tracker(), noise * sensors.sigma_phi * rng.standard_normal((n, 2))]
    )
    cart = _read(tracker(), steps[0])
    mask = np.zeros((n, 4))
    mask[:, 3] = 1.0
    values = np.zeros((n, 4))
    values[:, 3] = cart
    loop = embedded_loop(model, ctrl, params, io_delay=io_delay)
    changes = MeasurementChanges(seen, values, mask, steps)
    run = loop.run(params, n, test.force, None, changes)
    traj = Trajectory(t, run.x, tuple(str(s) for s in model.states))

    def current(applied: np.ndarray) -> np.ndarray:
        return applied + noise * (
            CURRENT_NOISE * rng.standard_normal(n) + drift(t, CURRENT_DRIFT, rng)
        )

    return {
        "t": t,
        "i1": current(run.u[:, 0]),
        "i2": current(run.u[:, 1]),
        "phi1": _read(traj["phi1"] + seen[:, 1], steps[1]),
        "phi2": _read(traj["phi2"] + seen[:, 2], steps[2]),
        "x": cart,
        "x_n": _read(measured_x_n(model, params, traj) + seen[:, 0], steps[0]),
        "w": test.force(t) + noise * FORCE_NOISE * rng.standard_normal(n),
    }
