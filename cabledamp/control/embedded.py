"""The embedded controller: one sample of a discrete-time observer-based state feedback.

The paper's state feedback (Sec. 3.2, Sec. 4) needs all six states z = [x_n, phi1, phi2, xd_n,
phid1, phid2]; the stand measures y = [x_n, phi1, phi2, x] (laser tracker, drive encoders, cart
position).  This module designs, at the sample time T_s (parameter ``Ts``, default 1 ms), a
controller a drive computer can run, and returns it as a model value of sympy expressions
(`EmbeddedController`) that the code generator translates to CasADi and C unchanged:

1. Operating point: the preloaded rest state of the nonlinear model, Eqs. (1)-(6), with the
   preload currents i1_pre = F_pre r_1 / k_t1, i2_pre = -F_pre r_2 / k_t2 (both cables carry
   F_pre, parameter ``F_pre``); the torque-mode Jacobians there (Eq. (35), physical coordinates).
2. The model with zero-order-held inputs (currents, cart position and velocity, tip force),
   discretized exactly at T_s (`scipy.signal.cont2discrete`, "zoh").
3. State feedback: the continuous design's poles (default the experiment's 30/35/40 Hz,
   zeta = 0.5, Sec. 4; or K_place2) mapped to z = exp(s T_s), with the closed-loop
   eigenvectors nearest the continuous design's (eigenstructure assignment,
   `control_design.place_matching`; the sampled continuous loop expm((A - B K) T_s) has exactly
   those poles and eigenvectors).  Emulating the continuous gain at 1 kHz instead moves the
   poles by up to 45 % (experiment) and 360 % (K_place2's 90 Hz pair, |s| T_s = 0.57).
4. Observer: a steady-state Kalman filter in "current" form (measurement update with y_k
   before u_k is computed, `scipy.linalg.solve_discrete_are`) on the discretized plant
   augmented with the tip force w as a random-walk state (without it a slowly varying w biases
   the state estimate and softens the loop at low frequency).  Noise model: sensor noise
   sigma_xn (laser tracker), sigma_phi (encoders); process noise from the current-loop error
   (sigma_i) and the change of w per sample (sigma_dw).  The cart position is a known input;
   its velocity is the backward difference of two samples (the previous x is a state).
5. Demanded-current modification (the paper: "the condition of always loaded cables is
   fulfilled by demanded torque modification"): the commanded tension of each cable,
   k_t1 i1 / r_1 and -k_t2 i2 / r_2, is floored at F_min, and each current is saturated at
   i_max.  The observer is fed the current actually commanded (after the limits), so saturation
   does not corrupt the estimate.

The design uses the nominal model, Eqs. (1)-(6); named effects in the parameter set (friction,
slack, actuator lag, delay, a second beam mode) are plant reality the loop has to tolerate
(`cabledamp.control.closed_loop.simulate_embedded` runs it on the model with them).

Internal state s = [zhat (6 predicted state deviations from the operating point), what (tip
force estimate), x_prev].  One step:

    zf     = zhat + M (y_{1:3} - y_op - C zhat)         measurement update ([z, w] estimate)
    u_raw  = u_pre - K_d zf_{1:6}
    i1     = min(max(u_raw_1, F_min r_1 / k_t1), i_max)
    i2     = max(min(u_raw_2, -F_min r_2 / k_t2), -i_max)
    zhat+  = A_a zf + B_a (u - u_pre) + E_ax x + E_axd (x - x_prev) / T_s
    x_prev+ = x
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.signal as sig
import sympy as sp

from cabledamp.control import design as cd
from cabledamp.core.errors import InputError
from cabledamp.core.params import Params, controller_setting

# noise model of the stand's sensors and drives (1-sigma), used by the Kalman design
NOISE_DEFAULTS: dict[str, float] = {
    "sigma_xn": 1e-5,  # m, laser-tracker tip position
    "sigma_phi": 1e-5,  # rad, drive encoder angle
    "sigma_dw": 1.0,  # N, change of the unmeasured tip force per sample (random walk)
    "sigma_i": 0.05,  # A, current-loop error per sample
}

EMBEDDED_DESIGNS: tuple[str, ...] = ("experiment", "K_place2")
N_OBS = 7  # observer states: six plant states and the tip force


@dataclass(frozen=True)
class EmbeddedController:
    """One sample of the discrete controller as sympy expressions of (y, s), numbers substituted."""

    Ts: float  # sample time [s] (parameter key Ts, default 1e-3)
    y: tuple[sp.Symbol, ...]  # measured y = [x_n, phi1, phi2, x] (4 symbols)
    s: tuple[sp.Symbol, ...]  # internal state symbols (observer state, previous cart position)
    u: tuple[sp.Expr, ...]  # commanded [i1, i2], preload, tension floor and saturation included
    s_next: tuple[sp.Expr, ...]  # next internal state, same symbols
    s0: tuple[float, ...]  # initial internal state (stand at rest at the operating point)
    info: dict[str, object]  # gains, poles, observer poles, preload currents, ...


Y_SYMBOLS: tuple[sp.Symbol, ...] = tuple(
    sp.Symbol(n, real=True) for n in ("y_x_n", "y_phi1", "y_phi2", "y_x")
)
S_NAMES: tuple[str, ...] = (
    "zhat_x_n",
    "zhat_phi1",
    "zhat_phi2",
    "zhat_xd_n",
    "zhat_phid1",
    "zhat_phid2",
    "what",
    "x_prev",
)
S_SYMBOLS: tuple[sp.Symbol, ...] = tuple(sp.Symbol(n, real=True) for n in S_NAMES)


def _lin(coeffs: np.ndarray, syms: tuple[sp.Symbol, ...], const: float = 0.0) -> sp.Expr:
    """sum_i coeffs[i] syms[i] + const with float coefficients (exact zeros dropped)."""
    terms = [sp.Float(float(c)) * z for c, z in zip(coeffs, syms, strict=True) if c != 0.0]
    if const != 0.0:
        terms.append(sp.Float(float(const)))
    return sp.Add(*terms) if terms else sp.Float(0.0)


def current_limits(params: Params) -> dict[str, float]:
    """Bounds on the commanded currents: tension floor F_min and drive limit i_max."""
    i_max = controller_setting(params, "i_max")
    F_min = controller_setting(params, "F_min")
    F_pre = controller_setting(params, "F_pre")
    i1_floor = F_min * params["r_1"] / params["k_t1"]
    i2_ceiling = -F_min * params["r_2"] / params["k_t2"]
    pre = cd.preload_currents(params, F_pre)
    if i1_floor >= i_max or -i2_ceiling >= i_max:
        raise InputError(
            "<parameters>",
            "F_min",
            f"the tension floor needs {max(i1_floor, -i2_ceiling):.3g} A, at or above "
            f"i_max = {i_max:g} A; lower F_min or raise i_max",
        )
    if F_pre < F_min:
        raise InputError(
            "<parameters>", "F_pre", f"preload {F_pre:g} N is below the floor F_min {F_min:g} N"
        )
    if abs(pre[0]) >= i_max or abs(pre[1]) >= i_max:
        raise InputError(
            "<parameters>",
            "F_pre",
            f"the preload needs {max(abs(pre)):.3g} A, at or above i_max = {i_max:g} A; "
            "lower F_pre or raise i_max",
        )
    return {"i_max": i_max, "F_min": F_min, "i1_floor": i1_floor, "i2_ceiling": i2_ceiling}


def discretize(model: dict[str, np.ndarray], Ts: float) -> dict[str, np.ndarray]:
    """ZOH discretization of the torque-mode model with inputs [i1, i2, x, xd, w]."""
    A, B, E = model["A"], model["B"], model["E"]
    Bfull = np.hstack([B, E])
    Cm = np.zeros((3, A.shape[0]))
    Cm[0, 0] = Cm[1, 1] = Cm[2, 2] = 1.0
    Ad, Bd, _, _, _ = sig.cont2discrete((A, Bfull, Cm, np.zeros((3, 5))), Ts, method="zoh")
    return {"Ad": Ad, "Bd": Bd[:, :2], "Ed": Bd[:, 2:], "Cm": Cm}


def observer_model(disc: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The discretized plant with the tip force as a random-walk state: [z (6), w]."""
    Ad, Bd, Ed, Cm = disc["Ad"], disc["Bd"], disc["Ed"], disc["Cm"]
    n = Ad.shape[0]
    Aa = np.block([[Ad, Ed[:, 2:3]], [np.zeros((1, n)), np.ones((1, 1))]])
    Ba = np.vstack([Bd, np.zeros((1, 2))])
    Ea = np.vstack([Ed[:, :2], np.zeros((1, 2))])
    Ca = np.hstack([Cm, np.zeros((Cm.shape[0], 1))])
    return {"Aa": Aa, "Ba": Ba, "Ea": Ea, "Ca": Ca}


def kalman_gain(
    obs: dict[str, np.ndarray], noise: dict[str, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state Kalman filter (current form) on the augmented model: gain M and prior P."""
    Aa, Ba, Ca = obs["Aa"], obs["Ba"], obs["Ca"]
    n = Aa.shape[0]
    G = np.hstack([Ba, np.eye(n)[:, -1:]])  # two current errors, then the tip-force change
    Qn = np.diag([noise["sigma_i"] ** 2, noise["sigma_i"] ** 2, noise["sigma_dw"] ** 2])
    Qd = G @ Qn @ G.T
    Rn = np.diag([noise["sigma_xn"] ** 2, noise["sigma_phi"] ** 2, noise["sigma_phi"] ** 2])
    P = sla.solve_discrete_are(Aa.T, Ca.T, Qd, Rn)
    P = 0.5 * (P + P.T)
    M = P @ Ca.T @ np.linalg.inv(Ca @ P @ Ca.T + Rn)
    return M, P


def _z_to_modes(z: np.ndarray, Ts: float) -> list[dict[str, float]]:
    """Continuous-equivalent modes s = ln(z)/Ts: oscillatory pairs and real poles (zeta 1)."""
    s = np.log(np.asarray(z, complex)) / Ts
    out = cd.modal(s)
    real = [
        {"f_hz": float(abs(p) / (2 * np.pi)), "zeta": 1.0}
        for p in s
        if abs(p.imag) <= 1e-9 * max(abs(p), 1.0)
    ]
    return sorted(out + real, key=lambda m: m["f_hz"])


def discrete_feedback(
    cont: cd.Design, disc: dict[str, np.ndarray], Ts: float
) -> tuple[np.ndarray, str]:
    """The discrete-equivalent gain: poles exp(s_j Ts), eigenvectors nearest the continuous ones.

    The sampled continuous closed loop expm((A - B K) Ts) has exactly these poles and
    eigenvectors; the eigenstructure assignment reproduces its poles exactly and its modal
    shapes as closely as the sampled input allows.  Falls back to the robust YT placement
    (`control_design.place`) when the matched eigenvectors are ill-conditioned.
    """
    lam, V = np.linalg.eig(cont.A_cl)
    z = np.exp(lam * Ts)
    K, err, cond = cd.place_matching(disc["Ad"], disc["Bd"], z, V)
    if err <= cd.POLE_TOL and cond < 1e8:
        return K, (
            f"eigenstructure matched to the continuous design: poles exp(s Ts) within "
            f"{err:.2g}, cond(V) = {cond:.3g}"
        )
    placed = cd.place(disc["Ad"], disc["Bd"], z)
    if not placed.ok:
        raise RuntimeError(f"discrete placement missed the poles by {placed.rel_error:.3g}")
    return placed.K, f"robust YT placement of exp(s Ts) (matching: cond(V) = {cond:.3g})"


def design_embedded_controller(
    params: Params,
    design: str = "experiment",
    noise: dict[str, float] | None = None,
) -> EmbeddedController:
    """Design the discrete observer-based controller at T_s for a parameter set."""
    if design not in EMBEDDED_DESIGNS:
        raise InputError(
            "<design>", design, f"embedded design must be one of {', '.join(EMBEDDED_DESIGNS)}"
        )
    noise = {**NOISE_DEFAULTS, **(noise or {})}
    Ts = controller_setting(params, "Ts")
    limits = current_limits(params)
    op = cd.operating_point(params)
    cont = cd.design(params, design, op)
    model = cont.model
    disc = discretize(model, Ts)
    Kd, how = discrete_feedback(cont, disc, Ts)
    obs = observer_model(disc)
    M, P = kalman_gain(obs, noise)
    Aa, Ba, Ea, Ca = obs["Aa"], obs["Ba"], obs["Ea"], obs["Ca"]
    obs_poles = np.linalg.eigvals(Aa @ (np.eye(N_OBS) - M @ Ca))
    if np.max(np.abs(obs_poles)) >= 1.0:
        raise RuntimeError("Kalman observer is not stable; check the noise model")
    Ka = np.hstack([Kd, np.zeros((2, 1))])  # the tip-force estimate is not fed back

    y_op = op.x[:3]
    u_pre = op.u
    zhat = S_SYMBOLS[:N_OBS]
    x_prev = S_SYMBOLS[N_OBS]
    y3 = Y_SYMBOLS[:3]
    y_x = Y_SYMBOLS[3]
    # zf = (I - M C) zhat + M (y - y_op): coefficients on zhat, on y, and a constant
    Fz = np.eye(N_OBS) - M @ Ca
    Fy = M
    f0 = -M @ y_op
    # u_raw = u_pre - K zf
    Gz, Gy, g0 = -Ka @ Fz, -Ka @ Fy, u_pre - Ka @ f0
    u_raw = [_lin(np.concatenate([Gz[i], Gy[i]]), zhat + y3, float(g0[i])) for i in range(2)]
    i1 = sp.Min(sp.Max(u_raw[0], sp.Float(limits["i1_floor"])), sp.Float(limits["i_max"]))
    i2 = sp.Max(sp.Min(u_raw[1], sp.Float(limits["i2_ceiling"])), sp.Float(-limits["i_max"]))
    u = (i1, i2)
    # zhat+ = Aa zf + Ba (u - u_pre) + Ea_x x + Ea_xd (x - x_prev)/Ts
    Hz, Hy, h0 = Aa @ Fz, Aa @ Fy, Aa @ f0 - Ba @ u_pre
    ex = Ea[:, 0] + Ea[:, 1] / Ts
    exp_ = -Ea[:, 1] / Ts
    s_next = []
    for i in range(N_OBS):
        lin_part = _lin(
            np.concatenate([Hz[i], Hy[i], [ex[i], exp_[i]]]),
            zhat + y3 + (y_x, x_prev),
            float(h0[i]),
        )
        s_next.append(lin_part + sp.Float(float(Ba[i, 0])) * i1 + sp.Float(float(Ba[i, 1])) * i2)
    s_next.append(y_x)

    Ad, Bd = disc["Ad"], disc["Bd"]
    cl_d = np.linalg.eigvals(Ad - Bd @ Kd)
    info: dict[str, object] = {
        "design": design,
        "design_f_hz": cont.f_hz,
        "design_zeta": cont.zeta,
        "Ts": Ts,
        "F_pre": op.F_pre,
        "u_pre": u_pre.tolist(),
        "x_op": op.x.tolist(),
        "y_op": [*y_op.tolist(), 0.0],
        **limits,
        "K_d": Kd,
        "K_c": cont.K,
        "feedback_method": how,
        "poles_z": cl_d,
        "poles_s_wanted": cont.placement.wanted,
        "feedback_modes": _z_to_modes(cl_d, Ts),
        "observer": "steady-state Kalman filter (current form) with the tip force as a "
        "random-walk state",
        "noise": noise,
        "M": M,
        "P": P,
        "observer_poles_z": obs_poles,
        "observer_modes": _z_to_modes(obs_poles, Ts),
        "Ad": Ad,
        "Bd": Bd,
        "Ed": disc["Ed"],
        "Cm": disc["Cm"],
        "Aa": Aa,
        "Ba": Ba,
        "Ca": Ca,
        "A": model["A"],
        "B": model["B"],
        "E": model["E"],
        "traps": cont.placement.traps,
        "s_names": S_NAMES,
        "y_names": ("x_n", "phi1", "phi2", "x"),
    }
    return EmbeddedController(
        Ts=Ts,
        y=Y_SYMBOLS,
        s=S_SYMBOLS,
        u=u,
        s_next=tuple(s_next),
        s0=tuple(0.0 for _ in S_SYMBOLS),
        info=info,
    )


def linear_loop(ctrl: EmbeddedController) -> dict[str, np.ndarray]:
    """The sampled closed loop without limits: state [z (6), zhat (7)], input w held per sample.

    Output x_n (deviation).  Used for the discrete frequency response (valid well below the
    Nyquist frequency, where a sampled-and-held w is close to the continuous one).
    """
    i = ctrl.info
    Ad, Ed, Kd = (np.asarray(i[k]) for k in ("Ad", "Ed", "K_d"))
    Aa, Ba, Ca, M = (np.asarray(i[k]) for k in ("Aa", "Ba", "Ca", "M"))
    Bd, Cm = np.asarray(i["Bd"]), np.asarray(i["Cm"])
    n, na = Ad.shape[0], Aa.shape[0]
    Ka = np.hstack([Kd, np.zeros((2, na - n))])
    # zf = (I - M Ca) zhat + M Cm z;  du = -Ka zf
    Ft, Fh = M @ Cm, np.eye(na) - M @ Ca
    top = np.hstack([Ad - Bd @ Ka @ Ft, -Bd @ Ka @ Fh])
    bot = np.hstack([Aa @ Ft - Ba @ Ka @ Ft, Aa @ Fh - Ba @ Ka @ Fh])
    A = np.vstack([top, bot])
    B = np.vstack([Ed[:, 2:3], np.zeros((na, 1))])
    C = np.zeros((1, n + na))
    C[0, 0] = 1.0
    return {"A": A, "B": B, "C": C, "Ts": np.array(ctrl.Ts)}
