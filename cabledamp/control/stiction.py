"""Steady sine responses of a box case at one tip-force amplitude, and what dry friction does.

A drive with dry friction tau_c (effect ``coulomb_friction``) sticks while the net torque on
it, k_t i - r F (the commanded torque less the cable's), stays within tau_c.  A stuck drive
holds its cable end still: the tip then sees the position mode, Eq. (31) (drives held, the
cables springs of stiffness k_L/L_i, their damping b_L/L_i), whatever current the controller
commands, and the damping of the torque-mode feedback is lost.  ``held_drive_db`` is that
figure, the floor friction can pin the loop to; ``explain`` sets a case's missed figure beside
it, beside the same case without friction, and beside the torque the controller commands.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cabledamp.control import closed_loop as cl
from cabledamp.control import design as cd
from cabledamp.control import embedded as em
from cabledamp.control import frequency as fr
from cabledamp.core.params import Params


@dataclass(frozen=True)
class SineRun:
    """One steady sine response on the nonlinear stand."""

    f_hz: float
    db: float  # |x_n/w| against the beam alone, dB
    torque_Nm: float  # commanded torque amplitude k_ti |di_i| at f, the larger drive
    drive_rad: float  # drive angle amplitude at f, the larger drive
    i_peak: float  # largest current, A
    faults: int  # samples flagged as sensor faults


@dataclass(frozen=True)
class SineResult:
    """The sine responses of one case at one tip-force amplitude."""

    amplitude: float  # N
    f_resonance: float  # Hz, the beam's resonance (Eq. (10))
    runs: tuple[SineRun, ...]

    def at(self, f_hz: float) -> SineRun:
        """The run at a frequency."""
        return min(self.runs, key=lambda r: abs(r.f_hz - f_hz))

    @property
    def resonance_db(self) -> float:
        """Reduction at the beam's resonance."""
        return self.at(self.f_resonance).db

    @property
    def worst(self) -> SineRun:
        """The run with the smallest reduction (the band figure)."""
        return max(self.runs, key=lambda r: r.db)

    @property
    def band_db(self) -> float:
        """The worst reduction over the resonance and the band frequencies."""
        return self.worst.db

    @property
    def i_sine(self) -> float:
        """Largest current of the runs, A."""
        return max((r.i_peak for r in self.runs), default=0.0)

    @property
    def faults(self) -> int:
        """Samples flagged over the runs."""
        return sum(r.faults for r in self.runs)

    def as_dict(self) -> dict[str, object]:
        """Plain values (JSON)."""
        return {
            "amplitude_N": self.amplitude,
            "resonance_db": self.resonance_db,
            "band_db": self.band_db,
            "f_band_hz": self.worst.f_hz,
            "i_sine_A": self.i_sine,
            "runs": [dict(r.__dict__) for r in self.runs],
        }


def sine_result(
    ctrl: em.EmbeddedController,
    params: Params,
    stand: Params,
    amplitude: float,
    freqs: tuple[float, ...],
    io_delay: int,
    substeps: int,
) -> SineResult:
    """Steady sines w = amplitude sin(2 pi f t) on the stand: 0.5 s settling, 0.5 s fitted."""
    Ts = ctrl.Ts
    m = int(round(1.0 / Ts))
    k_f = ctrl.s_names.index("n_faults")
    u_pre = np.asarray(ctrl.u_pre, float)
    kt = np.array([stand["k_t1"], stand["k_t2"]])
    runs = []
    for f in freqs:
        r = cl.simulate_embedded(
            stand,
            ctrl,
            m,
            lambda t, f=f: amplitude * np.sin(2 * np.pi * f * t),
            io_delay=io_delay,
            substeps=substeps,
        )
        if not np.all(np.isfinite(r.x_n)):
            inf = float("inf")
            runs.append(SineRun(float(f), inf, inf, inf, inf, -1))
            continue
        amp = abs(cl.sine_response(r.t, r.x_n, f, 0.5)) / amplitude
        db = float(20 * np.log10(amp / abs(fr.beam_frf(params, np.array([f]))[0])))
        du = r.u - u_pre
        torque = max(kt[i] * abs(cl.sine_response(r.t, du[:, i], f, 0.5)) for i in range(2))
        drive = max(abs(cl.sine_response(r.t, r.traj[f"phi{i + 1}"], f, 0.5)) for i in range(2))
        i_peak = float(np.max(np.abs(r.u)))
        runs.append(SineRun(float(f), db, float(torque), float(drive), i_peak, int(r.s[-1, k_f])))
    return SineResult(float(amplitude), fr.beam_resonance_hz(params), tuple(runs))


def held_drive_db(params: Params, stand: Params, f_hz: float) -> float:
    """|x_n/w| of the stand with both drives held (position mode, Eq. (31)) against the beam
    alone at f_hz, dB: what a loop whose drives stick in dry friction gives."""
    pm = cd.position_mode(cd.torque_mode(stand))
    f = np.array([f_hz])
    H = fr.frf(pm.A, pm.disturbance("w"), pm.C, f)
    return float(20 * np.log10(abs(H[0]) / abs(fr.beam_frf(params, f)[0])))


# a drive that moves less than this share of its frictionless angle is taken as held
HELD_MOTION = 0.3


@dataclass(frozen=True)
class Shortfall:
    """A reduction criterion a case misses at one amplitude, and why."""

    case: str
    amplitude: float  # N
    criterion: str  # "band_db" or "resonance_db"
    f_hz: float
    value_db: float
    limit_db: float
    held_db: float  # the same stand with the drives held (position mode)
    frictionless_db: float  # the same case without dry friction
    tau_c_Nm: float  # dry friction, the larger drive
    friction_force_N: float  # tau_ci / r_i along a cable, the larger drive
    torque_Nm: float  # commanded torque amplitude in the run
    frictionless_torque_Nm: float  # the frictionless loop's
    drive_motion: float  # drive angle amplitude over the frictionless loop's
    cause: str  # "friction holds the drives", "friction", "not friction"
    reason: str

    def as_dict(self) -> dict[str, object]:
        """Plain values (JSON)."""
        return dict(self.__dict__)


def _reason(s: Shortfall) -> str:
    head = (
        f"{s.value_db:.2f} dB at {s.f_hz:.3g} Hz with a {s.amplitude:g} N sine "
        f"(criterion {s.limit_db:g} dB); without dry friction {s.frictionless_db:.2f} dB, "
        f"with the drives held (position mode, Eq. (31)) {s.held_db:.2f} dB."
    )
    if s.cause == "not friction":
        return head + " The case misses the criterion without friction too: not a friction limit."
    torque = (
        f" Without friction the loop asks {s.frictionless_torque_Nm * 1e3:.1f} mN m of torque "
        f"amplitude of a drive ({s.frictionless_torque_Nm / s.tau_c_Nm:.2f} tau_c, tau_c = "
        f"{s.tau_c_Nm * 1e3:.3g} mN m); here it commands {s.torque_Nm * 1e3:.1f} mN m "
        f"({s.torque_Nm / s.tau_c_Nm:.2f} tau_c), the cable's torque from the tip's motion "
        "takes up most of it, and the drives move "
        f"{s.drive_motion:.0%} of their frictionless angle:"
    )
    if s.cause == "friction holds the drives":
        held = (
            " the drives stick, the cables act as springs on held drives and the torque-mode "
            f"damping is lost; the loop is {abs(s.value_db - s.held_db):.2f} dB from the "
            "held-drive figure, which misses the criterion (a physical limit of damping "
            "through a drive with dry friction at this amplitude, not a gain choice)."
        )
        return head + torque + held
    part = " the drives stick over part of each cycle and the damping is lost for that part."
    return head + torque + part


def explain(
    ctrl: em.EmbeddedController,
    params: Params,
    stand: Params,
    frictionless: Params,
    sine: SineResult,
    run: SineRun,
    criterion: tuple[str, float],
    case: str,
    io_delay: int,
    substeps: int,
) -> Shortfall:
    """Why a case misses a reduction criterion at one frequency and amplitude."""
    free = sine_result(ctrl, params, frictionless, sine.amplitude, (run.f_hz,), io_delay, substeps)
    fr_run = free.runs[0]
    taus = [float(stand.get(f"tau_c{i}", 0.0)) for i in (1, 2)]
    tau_c = max(taus)
    force = max(taus[i] / float(stand[f"r_{i + 1}"]) for i in range(2))
    motion = run.drive_rad / fr_run.drive_rad if fr_run.drive_rad > 0 else float("nan")
    name, limit = criterion
    if tau_c <= 0 or fr_run.db > limit:
        cause = "not friction"
    elif motion < HELD_MOTION:
        cause = "friction holds the drives"
    else:
        cause = "friction"
    s = Shortfall(
        case=case,
        amplitude=sine.amplitude,
        criterion=name,
        f_hz=run.f_hz,
        value_db=run.db,
        limit_db=limit,
        held_db=held_drive_db(params, frictionless, run.f_hz),
        frictionless_db=fr_run.db,
        tau_c_Nm=tau_c,
        friction_force_N=force,
        torque_Nm=run.torque_Nm,
        frictionless_torque_Nm=fr_run.torque_Nm,
        drive_motion=float(motion),
        cause=cause,
        reason="",
    )
    return Shortfall(**{**s.__dict__, "reason": _reason(s)})
