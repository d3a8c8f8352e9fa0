"""Sensor faults in the closed loop: what the embedded controller commands during and after one.

A `Fault` replaces or shifts one measured channel of y = [x_n, phi1, phi2, x] for a number of
samples (a dropout reads NaN or +-inf, a reading beyond the sensor's range, a jump, a reading
that stops updating); `fault_response` runs the nonlinear loop (`simulate_embedded`) with and
without it and measures what the fault did to the currents: the largest deviation, whether it
drove a current to the drive limit or the tension floor, the largest step between samples and
when the currents were back on the loop's without the fault.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cabledamp.control import closed_loop as cl
from cabledamp.control.embedded import Y_NAMES, EmbeddedController
from cabledamp.control.robustness import Case
from cabledamp.core.params import Params
from cabledamp.core.sensors import Sensors, quantize

FAULT_KINDS: tuple[str, ...] = ("nan", "inf", "-inf", "range", "jump", "frozen")
JUMP_M = 0.01  # m, the tracker's jump of a "jump" fault
BACK_TOL_A = 0.02  # A, currents within this of the loop without the fault count as back (with
# sensor noise: this and three times the fault-free run's current std)
LIMIT_TOL_A = 1e-6  # A, a current within this of a bound is at it

# the stands the faults are studied on: nominal and two corners of the default box (one more
# sample of delay, 2 ms current lag, full friction; soft/heavy/weak and stiff/light/strong)
STUDY_STANDS: dict[str, Case | None] = {
    "nominal": None,
    "combined": Case("combined", 1, 2e-3, (0.015, 0.015), -0.2, (0.2, 0.2), (-0.1, -0.1)),
    "stiff": Case("stiff", 1, 2e-3, (0.015, 0.015), 0.2, (-0.2, -0.2), (0.1, 0.1)),
}


def study_stand(params: Params, ctrl: EmbeddedController, case: Case | None) -> tuple[Params, int]:
    """The stand's parameter set and the I/O delay of a box case (None: the nominal stand)."""
    if case is None:
        return params, ctrl.n_delay
    return case.stand(params), ctrl.n_delay + case.extra_delay


@dataclass(frozen=True)
class Fault:
    """One channel of y corrupted for ``samples`` samples from ``start_s`` on."""

    channel: str  # one of Y_NAMES
    kind: str  # one of FAULT_KINDS
    samples: int
    start_s: float = 1.0

    def first(self, Ts: float) -> int:
        """Index of the first corrupted sample."""
        return int(round(self.start_s / Ts))


@dataclass(frozen=True)
class FaultResponse:
    """What a fault did to the commanded currents, against the same loop without it."""

    fault: Fault
    max_deviation_a: float  # largest |u - u without the fault| [A]
    at_limit: bool  # a current reached i_max or the tension floor where the fault-free did not
    max_step_a: float  # largest change of a current between two samples [A]
    ref_max_step_a: float  # the same in the loop without the fault (sensor noise) [A]
    back_after_s: float  # from the fault's last sample until the currents stay back [s]
    flagged: int  # samples the controller counted as faulty
    left_out: int = 0  # samples with an encoder left out of the update as stuck
    tip_rms_ratio: float = 1.0  # RMS of x_n over the last second against the fault-free run


def sensor_noise(params: Params, n: int, seed: int = 0) -> np.ndarray:
    """White noise on [x_n, phi1, phi2] at the stand's sensor levels (n x 3; their
    quantization is the loop's, `Sensors.steps`)."""
    return Sensors.of(params).noise_samples(n, seed)


def _corrupt(
    fault: Fault,
    ref: cl.LoopResult,
    y_op: list[float],
    noise: np.ndarray,
    r: float,
    steps: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> dict:
    """simulate_embedded's meas_override / meas_noise arguments that produce the fault."""
    n = noise.shape[0]
    j = Y_NAMES.index(fault.channel)
    k0 = fault.first(ref.t[1] - ref.t[0])
    sl = slice(k0, min(n, k0 + fault.samples))
    vals, mask = np.zeros((n, 4)), np.zeros((n, 4))
    if fault.kind == "jump":
        if j > 2:
            raise ValueError("a jump fault applies to x_n, phi1 or phi2")
        jumped = noise.copy()
        jumped[sl, j] += JUMP_M if j == 0 else JUMP_M / r
        return {"meas_noise": jumped}
    value = {"nan": np.nan, "inf": np.inf, "-inf": -np.inf}.get(fault.kind)
    if fault.kind == "range":
        value = y_op[j] + (0.5 if j == 0 else 10.0)
    elif fault.kind == "frozen":
        value = quantize(ref.traj.states[k0 - 1, j] + noise[k0 - 1, j], steps[j]) if j < 3 else 0.0
    elif value is None:
        raise ValueError(f"fault kind must be one of {', '.join(FAULT_KINDS)}")
    vals[sl, j], mask[sl, j] = value, 1.0
    return {"meas_override": (vals, mask), "meas_noise": noise}


def _at_bound(u: np.ndarray, ctrl: EmbeddedController) -> np.ndarray:
    """Per sample: a current at the drive limit or at the tension floor."""
    lim = ctrl.limits
    return (
        (u[:, 0] >= lim["i_max"] - LIMIT_TOL_A)
        | (u[:, 0] <= lim["i1_floor"] + LIMIT_TOL_A)
        | (u[:, 1] >= lim["i2_ceiling"] - LIMIT_TOL_A)
        | (u[:, 1] <= -lim["i_max"] + LIMIT_TOL_A)
    )


def fault_response(
    params: Params,
    ctrl: EmbeddedController,
    fault: Fault,
    force_amp: float,
    duration_s: float = 3.0,
    stand: Params | None = None,
    io_delay: int | None = None,
    noisy: bool = True,
) -> FaultResponse:
    """The loop on ``stand`` (default ``params``) under a tip-force sine at the beam's
    resonance, Eq. (28) (force_amp 0: at rest), with and without the fault; ``noisy``: the
    sensors carry the design's noise levels (the same noise in both runs)."""
    stand = params if stand is None else stand
    Ts = ctrl.Ts
    n = int(round(duration_s / Ts))
    wb = np.sqrt(params["k"] / params["m"])

    def w(t: np.ndarray) -> np.ndarray:
        return force_amp * np.sin(wb * t)

    noise = sensor_noise(params, n) if noisy else np.zeros((n, 3))
    steps = Sensors.of(params).steps if noisy else (0.0, 0.0, 0.0)
    ref = cl.simulate_embedded(
        stand, ctrl, n, w, io_delay=io_delay, meas_noise=noise, meas_steps=steps
    )
    y_op = list(ctrl.info.y_op)
    r = float(params["r_1"] if fault.channel == "phi1" else params["r_2"])
    res = cl.simulate_embedded(
        stand,
        ctrl,
        n,
        w,
        io_delay=io_delay,
        meas_steps=steps,
        **_corrupt(fault, ref, y_op, noise, r, steps),
    )
    dev = np.abs(res.u - ref.u).max(axis=1)
    k_end = fault.first(Ts) + fault.samples
    # with the sensors' noise and rounding two runs part by that noise: back is within it
    noise_a = 3.0 * float(np.std(ref.u[len(ref.u) // 2 :], axis=0).max()) if noisy else 0.0
    late = np.nonzero(dev > BACK_TOL_A + noise_a)[0]
    back = 0.0 if late.size == 0 else max(0.0, (late[-1] + 1 - k_end) * Ts)
    if not np.all(np.isfinite(res.u)):
        back = float("inf")
    n_faults = res.s[-1, ctrl.s_names.index("n_faults")]
    left_out = res.s[-1, ctrl.s_names.index("n_stuck")] if "n_stuck" in ctrl.s_names else 0.0
    last = res.t >= res.t[-1] - 1.0
    rms = float(np.sqrt(np.mean((res.x_n[last] - res.x_n[last].mean()) ** 2)))
    ref_rms = float(np.sqrt(np.mean((ref.x_n[last] - ref.x_n[last].mean()) ** 2)))
    return FaultResponse(
        fault=fault,
        max_deviation_a=float(dev.max()),
        at_limit=bool(np.any(_at_bound(res.u, ctrl) & ~_at_bound(ref.u, ctrl))),
        max_step_a=float(np.abs(np.diff(res.u, axis=0)).max()),
        ref_max_step_a=float(np.abs(np.diff(ref.u, axis=0)).max()),
        back_after_s=float(back),
        flagged=int(n_faults) if np.isfinite(n_faults) else -1,
        left_out=int(left_out) if np.isfinite(left_out) else -1,
        tip_rms_ratio=rms / ref_rms if ref_rms > 0 else float("nan"),
    )
