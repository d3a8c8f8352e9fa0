"""The quietest LQR that meets the damping criteria with the stand's sensors (Sec. 3.2, Sec. 4).

The sensors' errors (noise and quantization, `cabledamp.core.sensors.Sensors`) reach the
currents through observer and feedback.  For a design, `loop_figures` gives the stationary
current noise at rest of the linear sampled loop (std of each current and of its change per
sample, white sensor errors: quantization as a uniform error of its step) and the reduction
of x_n/w against the beam alone (Eq. (30)) at 5 Hz, at the beam's resonance (Eq. (10)) and at
15 Hz, w a continuous sinusoid seen at the sample instants (as `frequency.sinusoid_frf`).

`quiet_weights` searches the LQR family J = sum q_x x_n^2 + q_v xd_n^2 + (di1^2 + di2^2) on a
fixed logarithmic grid (no iteration whose path could depend on rounding) for the design that
meets every criterion with ``damping_margin_db`` to spare and has the least current noise; the
parameter key ``damping_margin_db`` is the user's knob between damping and current noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from cabledamp.control.discrete_design import (
    LinearDesign,
    controller_matrices,
    delay_augmented,
    lqr_gain,
)

# the reductions the embedded design must reach [dB] at 2 Hz (the lower end of the band of
# `cabledamp robustness`), 5 Hz, the beam's resonance and 15 Hz
CRITERIA_HZ: tuple[str, ...] = ("2 Hz", "5 Hz", "resonance", "15 Hz")
CRITERIA_DB: tuple[float, ...] = (10.0, 10.0, 20.0, 10.0)

# the LQR family searched: q_x [1/m^2] and q_v [s^2/m^2], r = 1 [1/A^2]
Q_X_GRID: tuple[float, ...] = tuple(10.0 ** (5.0 + k / 8.0) for k in range(33))  # 1e5..1e9
Q_V_GRID: tuple[float, ...] = tuple(10.0 ** (k / 2.0) for k in range(9))  # 1..1e4


@dataclass(frozen=True)
class LoopFigures:
    """Current noise at rest and the reductions of one design."""

    current_std: tuple[float, float]  # A, std of i1, i2 at rest
    step_std: tuple[float, float]  # A, std of the change of i1, i2 per sample
    reduction_db: tuple[float, ...]  # at `CRITERIA_HZ` (positive: below the beam alone)
    stable: bool

    @property
    def noise(self) -> float:
        """The larger current std [A]."""
        return max(self.current_std)

    def slack(self, margin_db: float) -> float:
        """The smallest reduction beyond its criterion plus margin [dB] (>= 0: all met)."""
        return min(r - c - margin_db for r, c in zip(self.reduction_db, CRITERIA_DB, strict=True))


@dataclass(frozen=True)
class WeightChoice:
    """The LQR weights chosen, why, and the family they were chosen from (the trade-off)."""

    weights: dict[str, float]
    figures: LoopFigures
    meets: bool  # every criterion met with the margin
    margin_db: float
    family: tuple[tuple[float, float, LoopFigures], ...]  # (q_x, q_v, figures) of the grid

    def describe(self) -> str:
        """One sentence for reports."""
        r = self.figures.reduction_db
        how = "the quietest design" if self.meets else "no design of the family met; the closest"
        return (
            f"{how} of the LQR family (q_x, q_v on a grid) with {self.margin_db:g} dB beyond "
            f"the criteria: {' / '.join(f'{v:.1f}' for v in r)} dB at "
            f"{' / '.join(CRITERIA_HZ)}, current noise at rest "
            f"{1e3 * self.figures.noise:.1f} mA (linear)"
        )


@dataclass(frozen=True)
class _Loop:
    """The sampled closed loop with the sensor errors and w as inputs."""

    A: np.ndarray
    B_noise: np.ndarray
    C_u: np.ndarray
    D_u: np.ndarray
    C_x: np.ndarray
    n_plant: int


def _closed(lin: LinearDesign) -> _Loop:
    """Plant behind the I/O delay and the controller (`controller_matrices`), closed."""
    smp, nd = lin.sampled, lin.n_delay
    Ap, Bp = delay_augmented(smp.A, smp.B, nd)
    Cp = np.hstack([smp.C, np.zeros((smp.C.shape[0], Ap.shape[0] - smp.A.shape[0]))])
    Ac, Bc, Cc, Dc = controller_matrices(lin)
    A = np.block([[Ap + Bp @ Dc @ Cp, Bp @ Cc], [Bc @ Cp, Ac]])
    Bv = np.vstack([Bp @ Dc, Bc])
    Cu = np.hstack([Dc @ Cp, Cc])
    Cx = np.zeros((1, A.shape[0]))
    Cx[0, smp.states.index("x_n")] = 1.0
    return _Loop(A, Bv, Cu, Dc, Cx, smp.A.shape[0])


def _noise(loop: _Loop, sigma: np.ndarray) -> tuple[tuple[float, float], tuple[float, float]]:
    """Stationary std of the currents and of their change per sample (discrete Lyapunov)."""
    V = np.diag(np.asarray(sigma, float) ** 2)
    X = sla.solve_discrete_lyapunov(loop.A, loop.B_noise @ V @ loop.B_noise.T)
    Su = loop.C_u @ X @ loop.C_u.T + loop.D_u @ V @ loop.D_u.T
    cross = loop.C_u @ loop.A @ X @ loop.C_u.T + loop.C_u @ loop.B_noise @ V @ loop.D_u.T
    Sd = 2.0 * Su - cross - cross.T
    std = np.sqrt(np.maximum(np.diag(Su), 0.0))
    step = np.sqrt(np.maximum(np.diag(Sd), 0.0))
    return (float(std[0]), float(std[1])), (float(step[0]), float(step[1]))


def _response(loop: _Loop, lin: LinearDesign, f_hz: np.ndarray) -> np.ndarray:
    """x_n/w at the sample instants, w a continuous sinusoid (`frequency.sinusoid_frf`)."""
    plant = lin.plant.model
    n, Ts = loop.n_plant, lin.sampled.dt
    out = np.empty(len(f_hz), complex)
    forcing = np.vstack([np.eye(n), np.zeros((loop.A.shape[0] - n, n))])
    for k, f in enumerate(f_hz):
        jw = 2j * np.pi * f
        z = np.exp(jw * Ts)
        X = np.linalg.solve(jw * np.eye(n) - plant.A, plant.E_w)
        G = z * X - lin.sampled.A @ X
        h = np.linalg.solve(z * np.eye(loop.A.shape[0]) - loop.A, forcing @ G)
        out[k] = (loop.C_x @ h)[0]
    return out


def criteria_hz(beam_hz: float) -> np.ndarray:
    """The frequencies of the criteria (`CRITERIA_HZ`)."""
    return np.array([2.0, 5.0, beam_hz, 15.0])


def loop_figures(
    lin: LinearDesign, sigma: np.ndarray, beam: np.ndarray, beam_hz: float
) -> LoopFigures:
    """Current noise at rest (sensor errors ``sigma`` of [x_n, phi1, phi2]) and reductions
    against the beam alone's response ``beam`` at `criteria_hz`."""
    loop = _closed(lin)
    stable = bool(np.max(np.abs(np.linalg.eigvals(loop.A))) < 1.0)
    if not stable:
        return LoopFigures((np.inf, np.inf), (np.inf, np.inf), (-np.inf,) * 4, False)
    std, step = _noise(loop, sigma)
    H = _response(loop, lin, criteria_hz(beam_hz))
    red = 20.0 * np.log10(np.abs(beam) / np.abs(H))
    return LoopFigures(std, step, tuple(float(r) for r in red), True)


def with_feedback(lin: LinearDesign, weights: dict[str, float]) -> LinearDesign:
    """The design with the LQR gain of ``weights`` in place of its own."""
    Aaug, Baug = delay_augmented(lin.sampled.A, lin.sampled.B, lin.n_delay)
    K = lqr_gain(Aaug, Baug, len(lin.plant.model.states), weights, refine=0)
    return LinearDesign(
        lin.plant, lin.sampled, lin.observer, lin.n_delay, lin.u_pre, K, lin.M, lin.P, lin.M_without
    )


def quiet_weights(
    lin: LinearDesign, sigma: np.ndarray, beam: np.ndarray, beam_hz: float, margin_db: float
) -> WeightChoice:
    """The LQR weights of the grid that meet the criteria with ``margin_db`` to spare at the
    least current noise (none meeting: the design closest to meeting them)."""
    family = []
    for q_v in Q_V_GRID:
        for q_x in Q_X_GRID:
            w = {"q_x": q_x, "q_v": q_v, "r": 1.0}
            family.append((q_x, q_v, loop_figures(with_feedback(lin, w), sigma, beam, beam_hz)))
    ok = [(fig.noise, i) for i, (_, _, fig) in enumerate(family) if fig.stable]
    meeting = [(n, i) for n, i in ok if family[i][2].slack(margin_db) >= 0.0]
    if meeting:
        _, best = min(meeting)
    else:
        _, best = max((family[i][2].slack(margin_db), i) for _, i in ok)
    q_x, q_v, fig = family[best]
    return WeightChoice(
        {"q_x": q_x, "q_v": q_v, "r": 1.0}, fig, bool(meeting), margin_db, tuple(family)
    )


RATIO_BAND_HZ = (2.0, 20.0)  # the band the drive-to-tip ratios span (`cabledamp robustness`)


@dataclass(frozen=True)
class DriveTipRatio:
    """How drive i's angle follows the tip: r = phi_i / x_n of the tip force's response."""

    g_min: float  # smallest |r| [rad/m]
    g_max: float  # largest |r| [rad/m]
    lag_enc: float  # largest |sin arg r| / sqrt(|r|) [(m/rad)^0.5]
    lag_tip: float  # largest |r| |sin arg r| [rad/m]


def drive_tip_ratios(lin: LinearDesign) -> tuple[DriveTipRatio, DriveTipRatio]:
    """phi_i / x_n of the tip force's response over `RATIO_BAND_HZ`, in the loop with the
    feedback and in the plant without it (the drives at the preload, as during a fault)."""
    plant = lin.plant.model
    loop = _closed(lin)
    n, Ts = loop.n_plant, lin.sampled.dt
    ix = [lin.sampled.states.index(q) for q in ("x_n", "phi1", "phi2")]
    forcing = np.vstack([np.eye(n), np.zeros((loop.A.shape[0] - n, n))])
    ratios: list[list[complex]] = [[], []]
    for f in np.geomspace(*RATIO_BAND_HZ, 40):
        jw = 2j * np.pi * f
        z = np.exp(jw * Ts)
        X = np.linalg.solve(jw * np.eye(n) - plant.A, plant.E_w)
        closed = np.linalg.solve(
            z * np.eye(loop.A.shape[0]) - loop.A, forcing @ (z * X - lin.sampled.A @ X)
        )
        for resp in (X[ix], closed[ix]):
            ratios[0].append(complex(resp[1] / resp[0]))
            ratios[1].append(complex(resp[2] / resp[0]))
    out = []
    for r in (np.array(ratios[0]), np.array(ratios[1])):
        g, lag = np.abs(r), np.abs(np.sin(np.angle(r)))
        out.append(
            DriveTipRatio(
                float(g.min()),
                float(g.max()),
                float(np.max(lag / np.sqrt(g))),
                float(np.max(g * lag)),
            )
        )
    return out[0], out[1]
