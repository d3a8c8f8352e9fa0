"""Frequency responses x_n/w: beam alone, cables uncontrolled, state feedback (Figs. 13, 14).

Everything is computed from the linear models of `control.design` (Jacobians of the
model value at the preloaded operating point) by direct evaluation C (jwI - A)^-1 E, never
through polynomial coefficients (which lose digits for the badly scaled torque-mode model).

The paper's claim (Sec. 4, Sec. 5): with feedback the sensitivity is reduced by 20 dB "up to
15 Hz".  `reduction` measures it as the worst case (the least reduction) of
20 log10 |H / H_beam| over 0.5-15 Hz, and at the beam's resonance f = sqrt(k/m) / 2 pi.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import control
import numpy as np
import scipy.linalg as sla

from cabledamp.control import design as cd
from cabledamp.control.embedded import EmbeddedController
from cabledamp.control.loop import SampledLoop, linear_loop
from cabledamp.control.models import PositionModel
from cabledamp.core.params import Params
from cabledamp.derivation import statespace
from cabledamp.numerics.simulate import preload_currents

BAND_HZ = (0.5, 15.0)  # the band of the -20 dB claim
CLAIM_DB = -20.0


def frf(A: np.ndarray, B: np.ndarray, C: np.ndarray, f_hz: np.ndarray) -> np.ndarray:
    """C (j 2 pi f I - A)^-1 B for a single input and output, at every f (python-control)."""
    A, B, C = np.asarray(A), np.asarray(B).reshape(-1, 1), np.asarray(C).reshape(1, -1)
    sys = control.ss(A, B, C, np.zeros((1, 1)))
    return np.atleast_1d(sys(2j * np.pi * np.atleast_1d(np.asarray(f_hz, float))))


def sinusoid_frf(loop: SampledLoop, f_hz: np.ndarray) -> np.ndarray:
    """x_n/w of a sampled loop at the sample instants, w = W e^{jwt} a continuous sinusoid.

    Over one sample the plant sees the sinusoid: x_{k+1} = A_d x_k + B_d u_k + G(w) W e^{jwkT}
    with G(w) = (jwI - A)^-1 (e^{jwT} I - e^{AT}) E_w = (zI - A_d) X(jw), exact for the held
    currents; X(jw) = (jwI - A)^-1 E_w is the continuous plant's state response and A_d =
    e^{AT} commutes with A.  The loop sees G(w) as an input to the plant states: its discrete
    response at z = e^{jwT} to that input, times G(w), is x_n/w.  Both responses are
    python-control evaluations of `StateSpace` systems.
    """
    f = np.atleast_1d(np.asarray(f_hz, float))
    jw = 2j * np.pi * f
    z = np.exp(jw * loop.system.dt)
    plant = loop.plant
    n = len(plant.states)
    X = control.ss(plant.A, plant.E_w[:, None], np.eye(n), np.zeros((n, 1)))(jw, squeeze=False)
    X = X[:, 0, :]  # states x frequencies
    G = z * X - loop.sampled.A @ X
    sysl = loop.system
    forcing = np.vstack([np.eye(n), np.zeros((sysl.nstates - n, n))])
    to_x_n = control.ss(sysl.A, forcing, sysl.C, np.zeros((1, n)), sysl.dt)(z, squeeze=False)
    return np.einsum("if,if->f", to_x_n[0], G)


def sampled_loop_frf(ctrl: EmbeddedController, f_hz: np.ndarray) -> np.ndarray:
    """x_n/w of the embedded controller's linear loop at the sample instants, w a continuous
    sinusoid (`sinusoid_frf`): the linear reference of a simulated sweep sampled at T_s (no
    hold on w, unlike `loop.linear_loop`'s system)."""
    return sinusoid_frf(linear_loop(ctrl), f_hz)


def beam_frf(params: Params, f_hz: np.ndarray) -> np.ndarray:
    """x_n/w of the beam alone, Eq. (30), from the derived realization (28)."""
    num, den = statespace.numeric_transfer(statespace.beam_alone(), "w", params)
    s = 2j * np.pi * np.asarray(f_hz, float)
    return np.polyval(num, s) / np.polyval(den, s)


def beam_resonance_hz(params: Params) -> float:
    """f = sqrt(k/m) / 2 pi (Eq. (10) inverted)."""
    return float(np.sqrt(params["k"] / params["m"]) / (2 * np.pi))


def design_frf(des: cd.Design, f_hz: np.ndarray, controlled: bool = True) -> np.ndarray:
    """x_n/w of a design's linear model, with (A - B K) or without (A) the feedback."""
    A = des.A_cl if controlled else des.model.A
    return frf(A, des.model.E_w, des.model.C, f_hz)


def reduction(
    params: Params,
    H_of_f: Callable[[np.ndarray], np.ndarray],
    band: tuple[float, float] = BAND_HZ,
) -> dict[str, object]:
    """Worst-case reduction over band and at the beam's resonance against the beam alone.

    ``H_of_f`` is a callable f -> complex response.  The band is sampled on 4000 log-spaced
    points with both ends, and the resonance exactly.
    """
    fn = H_of_f
    f = np.unique(np.concatenate([np.geomspace(*band, 4000), [beam_resonance_hz(params)]]))
    f = f[(f >= band[0]) & (f <= band[1])]
    r = 20 * np.log10(np.abs(fn(f)) / np.abs(beam_frf(params, f)))
    i = int(np.argmax(r))
    fb = beam_resonance_hz(params)
    at_res = float(20 * np.log10(abs(fn(np.array([fb]))[0]) / abs(beam_frf(params, [fb])[0])))
    return {
        "worst_db": float(r[i]),
        "f_worst_hz": float(f[i]),
        "best_db": float(r.min()),
        "at_resonance_db": at_res,
        "f_resonance_hz": fb,
        "band_hz": list(band),
        "meets_20db_band": bool(r[i] <= -20.0),
        "meets_20db_resonance": bool(at_res <= -20.0),
    }


@dataclass(frozen=True)
class FrequencyAnalysis:
    """Designs, the frequency grid and all responses of Figs. 13 and 14."""

    f: np.ndarray
    designs: dict[str, cd.Design]
    beam: np.ndarray
    position_open: np.ndarray
    torque_open: np.ndarray
    controlled: dict[str, np.ndarray]
    reductions: dict[str, dict]
    open_reductions: dict[str, dict]


def analyse(
    params: Params, f_hz: np.ndarray | None = None, op: cd.OperatingPoint | None = None
) -> FrequencyAnalysis:
    """All designs at the operating point and their x_n/w responses on f_hz (0.5-100 Hz)."""
    if f_hz is None:  # log grid with the beam's sharp resonance on it
        f = np.unique(np.concatenate([np.geomspace(0.5, 100.0, 800), [beam_resonance_hz(params)]]))
    else:
        f = np.asarray(f_hz, float)
    designs = cd.all_designs(params, op)
    ctrl = {n: design_frf(d, f) for n, d in designs.items()}
    red = {n: reduction(params, lambda ff, d=d: design_frf(d, ff)) for n, d in designs.items()}
    pos, tor = designs["K_place1"], designs["K_place2"]
    open_red = {
        "position": reduction(params, lambda ff: design_frf(pos, ff, controlled=False)),
        "torque": reduction(params, lambda ff: design_frf(tor, ff, controlled=False)),
    }
    return FrequencyAnalysis(
        f=f,
        designs=designs,
        beam=beam_frf(params, f),
        position_open=design_frf(pos, f, controlled=False),
        torque_open=design_frf(tor, f, controlled=False),
        controlled=ctrl,
        reductions=red,
        open_reductions=open_red,
    )


def eigenstructure(des: cd.Design) -> dict[str, object]:
    """Closed-loop poles, modes and the condition number of the eigenvector matrix."""
    lam, V = np.linalg.eig(des.A_cl)
    T = np.diag(sla.matrix_balance(des.model.A, permute=False, separate=True)[1][0])
    Vb = np.linalg.solve(T, V)
    Vb = Vb / np.linalg.norm(Vb, axis=0)
    return {
        "poles": lam,
        "modes": cd.modal(lam),
        "cond_V_balanced": float(np.linalg.cond(Vb)),
    }


def current_demand(des: cd.Design, f_hz: np.ndarray) -> np.ndarray:
    """Current change per newton of tip force, delta i / w (2 x nf complex).

    Torque mode: delta i = -K z.  Position mode: the current the drives need to make the
    rotors follow phi = -K [x_n, q] against inertia, bearing damping and cable tension, from
    the rotor rows of the torque-mode model: i_j = (phidd_j - A_j z6 - E_j d) / B_jj.
    """
    f = np.atleast_1d(np.asarray(f_hz, float))
    m = des.model
    out = np.empty((2, len(f)), complex)
    for i, ff in enumerate(f):
        jw = 2j * np.pi * ff
        z = np.linalg.solve(jw * np.eye(m.A.shape[0]) - des.A_cl, m.E_w)
        if des.mode == "torque":
            out[:, i] = -des.K @ z
            continue
        # position mode: rebuild the six states from [x_n, q] and phi = -K z
        if not isinstance(m, PositionModel):
            raise TypeError(f"{des.name}: a position-mode design needs a PositionModel")
        phi = -des.K @ z
        xn, q = z
        xdn = q + m.D_phi @ phi
        z6 = np.array([xn, phi[0], phi[1], xdn, jw * phi[0], jw * phi[1]])
        A6, B6 = m.torque.A, m.torque.B
        for j in range(2):
            row = m.torque.states.index(f"phid{j + 1}")  # rotor j's acceleration
            out[j, i] = ((jw**2) * phi[j] - A6[row] @ z6) / B6[row, j]
    return out


def cost(
    params: Params, des: cd.Design, f_band: tuple[float, float] = (0.5, 20.0)
) -> dict[str, object]:
    """Peak current per newton over f_band and the force amplitudes where the limits bite.

    A sinusoidal tip force of amplitude W demands |i_pre_j| + W max_f |delta i_j / w|: the
    drive limit i_max is reached at W = (i_max - |i_pre_j|) / peak_j, the tension floor at
    W = (|i_pre_j| - |i_floor_j|) / peak_j (the smaller of the two drives counts).
    """
    from cabledamp.control.embedded import current_limits

    lim = current_limits(params)
    u_pre = preload_currents(params)
    f = np.geomspace(*f_band, 2000)
    di = np.abs(current_demand(des, f))
    peak = di.max(axis=1)
    f_peak = f[di.argmax(axis=1)]
    floor = np.array([lim["i1_floor"], -lim["i2_ceiling"]])
    w_limit = (lim["i_max"] - np.abs(u_pre)) / peak
    w_floor = (np.abs(u_pre) - floor) / peak
    return {
        "peak_A_per_N": peak.tolist(),
        "f_peak_hz": f_peak.tolist(),
        "force_at_i_max_N": float(w_limit.min()),
        "force_at_tension_floor_N": float(w_floor.min()),
        "i_max": lim["i_max"],
        "u_pre": u_pre.tolist(),
        "gain_norm": float(np.linalg.norm(des.K, 2)),
    }
