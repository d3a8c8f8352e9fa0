"""The embedded controller: one sample of a discrete-time observer-based state feedback.

The paper's state feedback (Sec. 3.2, Sec. 4) needs all six states z = [x_n, phi1, phi2, xd_n,
phid1, phid2]; the stand measures y = [x_n, phi1, phi2, x] (laser tracker, drive encoders, cart
position).  This module designs, at the sample time T_s (parameter ``Ts``, default 1 ms), a
controller a drive computer can run on the stand as it is, and returns it as a model value of
sympy expressions (`EmbeddedController`) that the code generator translates to CasADi and C:

1. Operating point: the preloaded rest state of the nonlinear model, Eqs. (1)-(6), with the
   preload currents i1_pre = F_pre r_1 / k_t1, i2_pre = -F_pre r_2 / k_t2 (both cables carry
   F_pre, parameter ``F_pre``); the torque-mode Jacobians there (Eq. (35), physical
   coordinates).  When the current-loop time constants ``T_a1``, ``T_a2`` are given, the
   design model includes the current-loop lag (two torque states, effect ``actuator_lag``).
2. The model with zero-order-held inputs (currents, cart position and velocity, tip force),
   discretized exactly at T_s (`scipy.signal.cont2discrete`, "zoh"), and the computation and
   I/O delay: a current computed from the sample y_k reaches the drives ``n_delay`` samples
   later (parameter ``n_delay``, default 1; 0: at once).  The controller keeps the n_delay
   commands still on their way as states, so the design model is exact for the loop as run.
3. State feedback, one of `EMBEDDED_DESIGNS`:
   - ``lqg`` (default): the discrete LQR of the delay-augmented model (`solve_discrete_are`)
     with the weights `LQR_WEIGHTS` on the tip position and the currents; its poles are slower
     than the paper's and its loops keep their margins against one more sample of delay and
     a 2 ms current loop (`cabledamp.control.robustness`);
   - ``experiment`` (30/35/40 Hz, zeta 0.5, Sec. 4) and ``K_place2``: the continuous design's
     poles mapped to z = exp(s T_s) with the eigenvectors nearest the continuous design's
     (`control_design.place_matching`), the delay compensated by predicting the state n_delay
     samples ahead from the commands on their way (the delay's poles at z = 0).
   With the parameter keys ``design_f1``, ``design_f2``, ``design_f3`` [Hz] and
   ``design_zeta`` (all four; `cabledamp design --out` writes them) the default is the
   torque-mode pole placement at those poles (the ``experiment`` path) instead of ``lqg``.
4. Observer: a steady-state Kalman filter in "current" form (measurement update with y_k
   before u_k is computed) on the discretized plant augmented with the tip force w as a
   random-walk state.  Noise model: sensor noise sigma_xn (laser tracker), sigma_phi
   (encoders); process noise from the current-loop error (sigma_i) and the change of w per
   sample (sigma_dw).  The cart position is a known input; its velocity is the backward
   difference of two samples.  The observer is fed the current the drives actually receive
   (after the limits and the delay).
5. Demanded-current modification (the paper: "the condition of always loaded cables is
   fulfilled by demanded torque modification"): the commanded tension of each cable is
   floored at F_min, and each current is saturated at i_max.
6. Fault handling (`FAULT_LIMITS`): a sample is a fault when a measurement is not finite or
   out of range (|x_n - x_n_op|, |phi_i - phi_i_op|, |x| beyond their bounds; the tests
   |v| < bound are false for NaN and +-inf), when the tracker's innovation jumps by more than
   the gate x_n_gate in one sample (an encoder's by more than x_n_gate / r_i), when an encoder
   is stuck (its reading unchanged while the estimated tip travels more than stuck_travel,
   counting only samples with a tip speed above stuck_rate), or when the tracker repeats its
   reading for frozen_time while an encoder moves (it stopped updating).  On a fault the
   controller commands the preload, skips the measurement update (the observer predicts on),
   holds the previous cart position and counts; after ``reacquire`` consecutive faults the
   jump gate opens so that a lasting offset is taken up.  The feedback returns through
   `Recovery`: held at the preload while the observer's error decays, then ramped in.  All
   of it is sympy Piecewise in the model value (CasADi if_else), so the C and the FMU have
   it too.  Fault output: [flag, count], flag = sum of `FAULT_BITS`; count = faulty samples
   since the start.
7. Start-up: from s0 (zero deviations, the commands on their way at the preload, not
   started) the first valid sample is taken as the operating point: its x_n, phi1, phi2
   become references the later samples are measured against (encoders count from where the
   stand rests, and a real stand rests a little elsewhere than the model's x_op).  So the
   first output is the preload, with no step, wherever the stand rests.

Internal state s = [zhat (predicted state deviations), what (tip force estimate), the commands
on their way u_{k-1} .. u_{k-n_delay} (deviations from the preload), x_prev, phi_prev (2),
tip travel with an unchanged encoder (2), consecutive faults, fault count, start-up
references of x_n, phi1, phi2, started, the last valid tracker reading, samples it repeated
while an encoder moved, recover].  One step, with ok the fault test and share the feedback's
share after a fault (`Recovery`):

    e      = y_{1:3} - y_op - C zhat                    innovation
    zf     = zhat + M e                                 measurement update ([z, w] estimate)
    u_raw  = u_pre - K_z zf_z - K_u u_way
    i      = preload if not ok else limited (u_pre + share (u_raw - u_pre))
    zhat+  = A_a zf + B_a u_applied + E_ax x + E_axd (x - x_prev) / T_s   (zf -> zhat if not ok)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.signal as sig
import sympy as sp

from cabledamp.control import design as cd
from cabledamp.control.models import LinearModel
from cabledamp.core.errors import InputError
from cabledamp.core.params import (
    CONTROLLER_DEFAULTS,
    Params,
    controller_setting,
    placement_request,
)
from cabledamp.derivation.effects import with_effects
from cabledamp.derivation.model import paper_model

# noise model of the stand's sensors and drives (1-sigma), used by the Kalman design
NOISE_DEFAULTS: dict[str, float] = {
    "sigma_xn": 1e-5,  # m, laser-tracker tip position
    "sigma_phi": 1e-5,  # rad, drive encoder angle
    "sigma_dw": 1.0,  # N, change of the unmeasured tip force per sample (random walk)
    "sigma_i": 10.0,  # A, current-loop error per sample (large: recovers the LQR loop, LTR)
}

# LQR weights of the default design: J = sum q_x x_n^2 + q_v xd_n^2 + r (di1^2 + di2^2)
LQR_WEIGHTS: dict[str, float] = {"q_x": 1e8, "q_v": 1e3, "r": 1.0}

# fault detection (Sec. "fault handling" above)
FAULT_LIMITS: dict[str, float] = {
    "x_n_range": 0.02,  # m, largest |x_n - x_n_op| taken as a valid tracker reading
    "phi_range": 3.0,  # rad, largest |phi_i - phi_i_op| taken as a valid encoder reading
    "x_range": 1.0,  # m, largest |x| taken as a valid cart position
    "x_n_gate": 3e-3,  # m, largest tracker innovation in one sample, and largest encoder
    # innovation as cable length r_i * phi_i (beyond: a jump)
    "reacquire": 50.0,  # consecutive faulty samples after which the jump gate opens
    "stuck_rate": 1e-3,  # m/s, estimated tip speed counted as motion
    "stuck_eps": 1e-12,  # rad, an encoder reading changed by less than this is unchanged
    "stuck_travel": 1e-4,  # m, estimated tip travel with an encoder reading unchanged that
    # makes the encoder stuck (the cables tie the drives to the tip: 0.1 mm is ~5 mrad of
    # drive travel; a drive held by dry friction lets the tip move a few um only)
    "frozen_eps": 1e-12,  # m, a tracker reading changed by less than this is unchanged
    "frozen_time": 5e-3,  # s, time the tracker may repeat its reading while an encoder's
    # reading changes (a tracker that stopped updating; a live one never repeats its noise)
    "frozen_dphi": 1e-8,  # rad, an encoder change per sample that moves the tip far more than
    # frozen_eps (a stand creeping to rest moves its drives 1e-10 rad and its tip 1e-12 m)
    "settle_decay": 0.05,  # after a long outage, feedback returns once the observer's slowest
    # mode has decayed to this fraction (hold), then ramps in over as many samples again
    "outage_full": 10.0,  # faulty samples in a row after which the whole hold and ramp apply
}
FAULT_BITS: dict[str, int] = {"range": 1, "jump": 2, "stuck": 4, "frozen": 8}

FRICTION_SPEED = 2e-3  # rad/s, speed scale of the smooth sign in the friction compensation

EMBEDDED_DESIGNS: tuple[str, ...] = ("lqg", "experiment", "K_place2")
DEFAULT_DESIGN = "lqg"
DEFAULT_N_DELAY = int(CONTROLLER_DEFAULTS["n_delay"])


MEASURED: tuple[str, ...] = ("x_n", "phi1", "phi2")  # the states the stand measures
Y_NAMES: tuple[str, ...] = (*MEASURED, "x")  # the controller's input y (the cart: known)


@dataclass(frozen=True, eq=False)
class DesignPlant:
    """The design plant: torque mode (35) at the preloaded rest, with the current-loop lag."""

    model: LinearModel  # continuous; inputs [i1, i2], disturbances [x, xd, w]
    x_op: np.ndarray  # the rest state it is linearized at
    lag: bool  # the current-loop lag states (effect actuator_lag) are in the model


@dataclass(frozen=True, eq=False)
class LinearDesign:
    """The linear design the controller's expressions are built from (steps 1-4 above)."""

    plant: DesignPlant
    sampled: LinearModel  # the plant with ZOH at Ts; outputs the measured [x_n, phi1, phi2]
    observer: LinearModel  # the sampled plant with the tip force as a state (state "w")
    n_delay: int  # samples of I/O delay
    u_pre: np.ndarray  # preload currents [i1, i2]
    K_d: np.ndarray  # feedback on [plant states, commands on their way]
    M: np.ndarray  # Kalman gain, current form
    P: np.ndarray  # the Kalman filter's prior covariance

    @property
    def K_z(self) -> np.ndarray:
        """The feedback on the plant-state estimate."""
        return self.K_d[:, : len(self.plant.model.states)]

    @property
    def K_u(self) -> np.ndarray:
        """The feedback on the commands on their way."""
        return self.K_d[:, len(self.plant.model.states) :]

    @property
    def y_op(self) -> np.ndarray:
        """The measurement [x_n, phi1, phi2, x] at the operating point."""
        idx = [self.plant.model.states.index(q) for q in MEASURED]
        return np.array([*self.plant.x_op[idx], 0.0])


@dataclass(frozen=True, eq=False)
class EmbeddedController:
    """One sample of the discrete controller as sympy expressions of (y, s), numbers substituted."""

    Ts: float  # sample time [s] (parameter key Ts, default 1e-3)
    y: tuple[sp.Symbol, ...]  # measured y = [x_n, phi1, phi2, x] (4 symbols)
    s: tuple[sp.Symbol, ...]  # internal state symbols (observer, commands on their way, ...)
    u: tuple[sp.Expr, ...]  # commanded [i1, i2], preload, limits and fault handling included
    s_next: tuple[sp.Expr, ...]  # next internal state, same symbols
    s0: tuple[float, ...]  # initial internal state (stand at rest at the operating point)
    s_op: tuple[float, ...]  # running internal state at the operating point (started)
    linear: LinearDesign  # the models, gains and observer behind the expressions
    limits: dict[str, float]  # `current_limits`: i_max, F_min, i1_floor, i2_ceiling
    info: dict[str, object]  # what the reports and the generated files state (JSON-ready)
    fault: tuple[sp.Expr, ...] = ()  # [flag of this sample, faulty samples so far]

    @property
    def s_names(self) -> tuple[str, ...]:
        """Names of the internal state."""
        return tuple(str(q) for q in self.s)

    @property
    def n_delay(self) -> int:
        """Samples of I/O delay the controller is designed for."""
        return self.linear.n_delay

    @property
    def u_pre(self) -> np.ndarray:
        """Preload currents [i1, i2], the output at the operating point."""
        return self.linear.u_pre


Y_SYMBOLS: tuple[sp.Symbol, ...] = tuple(
    sp.Symbol(n, real=True) for n in ("y_x_n", "y_phi1", "y_phi2", "y_x")
)


# coefficients below this fraction of their row's largest are rounding residue of exact zeros
# (LAPACK's Riccati, Kalman and ZOH results differ in the last bits between machines; the
# bundled design's smallest genuine coefficient is 1e-8 of its row's largest)
ZERO_RESIDUE = 1e-12


def snap_zeros(coeffs: np.ndarray, const: float = 0.0) -> tuple[np.ndarray, float]:
    """The row with residue (|c| <= `ZERO_RESIDUE` of the row's largest) set to exact zeros.

    So the structure of the emitted code (which products CasADi folds away) does not depend on
    the machine's rounding.
    """
    row = np.asarray(coeffs, float)
    scale = float(np.max(np.abs(row), initial=abs(const)))
    cut = ZERO_RESIDUE * scale
    row = np.where(np.abs(row) <= cut, 0.0, row)
    return row, (0.0 if abs(const) <= cut else float(const))


def _lin(coeffs: np.ndarray, syms: tuple[sp.Symbol, ...], const: float = 0.0) -> sp.Expr:
    """sum_i coeffs[i] syms[i] + const with float coefficients (residue zeros dropped)."""
    row, const = snap_zeros(coeffs, const)
    terms = [sp.Float(float(c)) * z for c, z in zip(row, syms, strict=True) if c != 0.0]
    if const != 0.0:
        terms.append(sp.Float(const))
    return sp.Add(*terms) if terms else sp.Float(0.0)


def n_delay(params: Params) -> int:
    """The computation and I/O delay in samples (parameter ``n_delay``, default 1)."""
    v = controller_setting(params, "n_delay")
    if v != int(v) or v < 0:
        raise InputError("<parameters>", "n_delay", f"must be a whole number >= 0, got {v:g}")
    return int(v)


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


def design_model(params: Params, op: cd.OperatingPoint) -> DesignPlant:
    """Torque-mode Jacobians at op, with the current-loop lag when T_a1, T_a2 are given."""
    from cabledamp.numerics.simulate import equilibrium

    lag = "T_a1" in params and "T_a2" in params
    model = with_effects(paper_model(), ["actuator_lag"] if lag else [])
    x_op = equilibrium(model, params, op.u) if lag else op.x
    return DesignPlant(cd.linearized(model, params, x_op, op.u), np.asarray(x_op, float), lag)


def discretize(model: LinearModel, Ts: float) -> LinearModel:
    """ZOH discretization at Ts, inputs and disturbances held; outputs the measured states."""
    Bfull = np.hstack([model.B, model.E])
    Cm = np.zeros((len(MEASURED), len(model.states)))
    for i, q in enumerate(MEASURED):
        Cm[i, model.states.index(q)] = 1.0
    D = np.zeros((len(MEASURED), Bfull.shape[1]))
    Ad, Bd, _, _, _ = sig.cont2discrete((model.A, Bfull, Cm, D), Ts, method="zoh")
    nu = len(model.inputs)
    return LinearModel(
        Ad,
        Bd[:, :nu],
        Bd[:, nu:],
        Cm,
        states=model.states,
        inputs=model.inputs,
        disturbances=model.disturbances,
        outputs=MEASURED,
        dt=Ts,
    )


def delay_augmented(Ad: np.ndarray, Bd: np.ndarray, nd: int) -> tuple[np.ndarray, np.ndarray]:
    """[z, u_{k-1}, .., u_{k-nd}]: z+ = Ad z + Bd u_{k-nd}, the commands shifted by one."""
    n = Ad.shape[0]
    if nd == 0:
        return Ad.copy(), Bd.copy()
    N = n + 2 * nd
    A = np.zeros((N, N))
    B = np.zeros((N, 2))
    A[:n, :n] = Ad
    A[:n, n + 2 * (nd - 1) :] = Bd
    B[n : n + 2] = np.eye(2)
    for j in range(1, nd):
        A[n + 2 * j : n + 2 * j + 2, n + 2 * (j - 1) : n + 2 * j] = np.eye(2)
    return A, B


def observer_model(disc: LinearModel, leak: float = 1.0) -> LinearModel:
    """The sampled plant with the tip force as a state "w": [z, w], w+ = leak w + noise.

    leak = 1: a random walk (integrating); leak = exp(-T_s / T_w) < 1: a first-order
    Gauss-Markov force of correlation time T_w (a leaky estimate).  The cart's position and
    velocity stay disturbances (known inputs).
    """
    n = len(disc.states)
    cart = ("x", "xd")
    Aa = np.block(
        [[disc.A, disc.disturbance_columns("w")], [np.zeros((1, n)), np.full((1, 1), leak)]]
    )
    Ba = np.vstack([disc.B, np.zeros((1, len(disc.inputs)))])
    Ea = np.vstack([disc.disturbance_columns(*cart), np.zeros((1, len(cart)))])
    Ca = np.hstack([disc.C, np.zeros((len(disc.outputs), 1))])
    return LinearModel(
        Aa,
        Ba,
        Ea,
        Ca,
        states=(*disc.states, "w"),
        inputs=disc.inputs,
        disturbances=cart,
        outputs=disc.outputs,
        dt=disc.dt,
    )


def kalman_gain(obs: LinearModel, noise: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state Kalman filter (current form) on the observer model: gain M and prior P.

    scipy's `solve_discrete_are`: python-control's dlqe refuses valid stands (its symmetry test
    of G Q G^T allows one eps absolute, less than the product's rounding on some stands).
    """
    n = len(obs.states)
    G = np.hstack([obs.B, np.eye(n)[:, [obs.states.index("w")]]])  # current errors, dw
    Qn = np.diag([noise["sigma_i"] ** 2, noise["sigma_i"] ** 2, noise["sigma_dw"] ** 2])
    Qd = G @ Qn @ G.T
    Rn = np.diag([noise["sigma_xn"] ** 2, noise["sigma_phi"] ** 2, noise["sigma_phi"] ** 2])
    P = sla.solve_discrete_are(obs.A.T, obs.C.T, Qd, Rn)
    P = 0.5 * (P + P.T)
    M = P @ obs.C.T @ np.linalg.inv(obs.C @ P @ obs.C.T + Rn)
    return M, P


def _z_to_modes(z: np.ndarray, Ts: float) -> list[dict[str, float]]:
    """Continuous-equivalent modes s = ln(z)/Ts: oscillatory pairs and real poles (zeta 1)."""
    z = np.asarray(z, complex)
    z = z[np.abs(z) > 1e-12]  # the delay's poles at z = 0 have no continuous equivalent
    s = np.log(z) / Ts
    out = cd.modal(s)
    real = [
        {"f_hz": float(abs(p) / (2 * np.pi)), "zeta": 1.0}
        for p in s
        if abs(p.imag) <= 1e-9 * max(abs(p), 1.0)
    ]
    return sorted(out + real, key=lambda m: m["f_hz"])


def discrete_feedback(cont: cd.Design, disc: LinearModel, Ts: float) -> tuple[np.ndarray, str]:
    """The discrete-equivalent gain: poles exp(s_j Ts), eigenvectors nearest the continuous ones.

    The sampled continuous closed loop expm((A - B K) Ts) has exactly these poles and
    eigenvectors; the eigenstructure assignment reproduces its poles exactly and its modal
    shapes as closely as the sampled input allows.  Falls back to the robust YT placement
    (`control_design.place`) when the matched eigenvectors are ill-conditioned.
    """
    lam, V = np.linalg.eig(cont.A_cl)
    z = np.exp(lam * Ts)
    K, err, cond = cd.place_matching(disc.A, disc.B, z, V)
    if err <= cd.POLE_TOL and cond < 1e8:
        return K, (
            f"eigenstructure matched to the continuous design: poles exp(s Ts) within "
            f"{err:.2g}, cond(V) = {cond:.3g}"
        )
    placed = cd.place(disc.A, disc.B, z)
    if not placed.ok:
        raise RuntimeError(f"discrete placement missed the poles by {placed.rel_error:.3g}")
    return placed.K, f"robust YT placement of exp(s Ts) (matching: cond(V) = {cond:.3g})"


def predictor_gain(Kd: np.ndarray, Ad: np.ndarray, Bd: np.ndarray, nd: int) -> np.ndarray:
    """u_k = -Kd z_{k+nd}, z_{k+nd} predicted from z_k and the commands on their way."""
    blocks = [Kd @ np.linalg.matrix_power(Ad, nd)]
    blocks += [Kd @ np.linalg.matrix_power(Ad, i) @ Bd for i in range(nd)]
    return np.hstack(blocks)


def lqr_gain(Aaug: np.ndarray, Baug: np.ndarray, n: int, weights: dict[str, float]) -> np.ndarray:
    """Discrete LQR of the delay-augmented model (tip position, tip speed and current weights).

    scipy, not python-control's dlqr: dlqr's gain (scipy.linalg.solve) differs in the last digit.
    """
    Q = np.zeros_like(Aaug)
    Q[0, 0] = weights["q_x"]
    Q[3, 3] = weights["q_v"]
    R = weights["r"] * np.eye(2)
    X = sla.solve_discrete_are(Aaug, Baug, Q, R)
    return np.linalg.solve(R + Baug.T @ X @ Baug, Baug.T @ X @ Aaug)


def state_names(states: tuple[str, ...], nd: int) -> tuple[str, ...]:
    """Names of the controller's internal state."""
    return (
        tuple(f"zhat_{q}" for q in states)
        + ("what",)
        + tuple(f"u_way{j + 1}_{i + 1}" for j in range(nd) for i in range(2))
        + ("x_prev", "phi1_prev", "phi2_prev", "stuck1", "stuck2", "n_consec", "n_faults")
        + ("x_n_ref", "phi1_ref", "phi2_ref", "started")
        + ("x_n_prev", "frozen", "recover")
    )


# the internal state of the default design on the bundled parameters (no current-loop lag,
# DEFAULT_N_DELAY); a design's own names are info["s_names"]
S_NAMES: tuple[str, ...] = state_names(cd.STATE_NAMES, DEFAULT_N_DELAY)


@dataclass(frozen=True)
class Recovery:
    """The feedback's return after a fault, in samples: held at the preload, then ramped in.

    The state ``recover`` counts up by one per valid sample to ``ramp`` (full feedback) and
    down by ``drop`` per faulty sample to ``-hold``; the feedback's share is recover / ramp,
    clipped to [0, 1].  The hold lets the observer's error decay before it is fed back: the
    Kalman filter's slowest modes are real poles near z = -1 (the sampled plant's zeros that
    the large current-error noise recovers the LQR loop through), so a large innovation on
    the first valid sample after an outage rings at half the sample rate.
    """

    hold: int  # samples at the preload after a long outage
    ramp: int  # samples over which the feedback returns
    drop: float  # fall of ``recover`` per faulty sample

    @property
    def cap(self) -> float:
        """``recover`` in normal operation (full feedback)."""
        return float(self.ramp)


def recovery_schedule(observer_poles: np.ndarray, limits: dict[str, float]) -> Recovery:
    """Hold until the slowest observer mode has decayed to ``settle_decay``, ramp as long."""
    rho = float(np.max(np.abs(observer_poles)))
    hold = max(1, int(np.ceil(np.log(limits["settle_decay"]) / np.log(rho))))
    return Recovery(hold=hold, ramp=hold, drop=2.0 * hold / limits["outage_full"])


def _placed(
    params: Params,
    design: str,
    op: cd.OperatingPoint,
    request: tuple[tuple[float, float, float], float] | None,
    Ts: float,
) -> cd.Design:
    """The continuous design, at the parameter set's poles when it asks for them."""
    if request is None:
        return cd.design(params, design, op)
    f_hz, zeta = request
    fastest = max(f_hz) * 2 * np.pi * Ts
    if fastest > 1.0:
        raise InputError(
            "<parameters>",
            "design_f1",
            f"{max(f_hz):g} Hz is too fast for Ts = {Ts:g} s (|s| Ts = {fastest:.2f} > 1)",
        )
    try:
        return cd.design(params, design, op, f_hz=f_hz, zeta=zeta)
    except RuntimeError as exc:
        raise InputError("<parameters>", "design_f1", f"cannot place these poles ({exc})")


def design_embedded_controller(
    params: Params,
    design: str | None = None,
    noise: dict[str, float] | None = None,
    weights: dict[str, float] | None = None,
    force_leak_s: float | None = None,
    friction_comp: tuple[float, float] | None = None,
) -> EmbeddedController:
    """Design the discrete observer-based controller at T_s for a parameter set.

    ``design`` None: pole placement at the parameter set's design_f1..3, design_zeta when it
    has them (the "experiment" path at those poles), else `DEFAULT_DESIGN`; a name: that
    design with its own poles.
    """
    request = placement_request(params) if design is None else None
    if design is None:
        design = "experiment" if request else DEFAULT_DESIGN
    if design not in EMBEDDED_DESIGNS:
        raise InputError(
            "<design>", design, f"embedded design must be one of {', '.join(EMBEDDED_DESIGNS)}"
        )
    noise = {**NOISE_DEFAULTS, **(noise or {})}
    weights = {**LQR_WEIGHTS, **(weights or {})}
    Ts = controller_setting(params, "Ts")
    nd = n_delay(params)
    limits = current_limits(params)
    op = cd.operating_point(params)
    plant = design_model(params, op)
    n = len(plant.model.states)
    disc = discretize(plant.model, Ts)
    Ad, Bd = disc.A, disc.B
    Aaug, Baug = delay_augmented(Ad, Bd, nd)
    cont = None
    if design == "lqg":
        Kaug = lqr_gain(Aaug, Baug, n, weights)
        how = (
            f"discrete LQR of the model with {nd} sample(s) of I/O delay"
            + (" and the current-loop lag" if plant.lag else "")
            + f" (q_x = {weights['q_x']:g} 1/m^2, q_v = {weights['q_v']:g} s^2/m^2, "
            f"r = {weights['r']:g} 1/A^2)"
        )
    else:
        cont = _placed(params, design, op, request, Ts)
        disc6 = discretize(cont.model, Ts)
        K6, how = discrete_feedback(cont, disc6, Ts)
        if request:
            how = (
                f"torque-mode pole placement at {', '.join(f'{f:g}' for f in cont.f_hz)} Hz, "
                f"zeta {cont.zeta:g} (parameter keys design_f1..3, design_zeta); " + how
            )
        Kd = np.hstack([K6, np.zeros((2, n - 6))])  # current-loop lag states not fed back
        Kaug = predictor_gain(Kd, Ad, Bd, nd)
        if nd:
            how += f"; {nd} sample(s) of I/O delay compensated by state prediction"
    Kz, Ku = Kaug[:, :n], Kaug[:, n:]
    leak = 1.0 if not force_leak_s else float(np.exp(-Ts / force_leak_s))
    obs = observer_model(disc, leak)
    M, P = kalman_gain(obs, noise)
    Aa, Ba, Ca = obs.A, obs.B, obs.C
    na = n + 1
    obs_poles = np.linalg.eigvals(Aa @ (np.eye(na) - M @ Ca))
    if np.max(np.abs(obs_poles)) >= 1.0:
        raise RuntimeError("Kalman observer is not stable; check the noise model")
    cl_d = np.linalg.eigvals(Aaug - Baug @ Kaug)
    if np.max(np.abs(cl_d)) >= 1.0:
        raise RuntimeError("the state feedback does not stabilize the design model")

    names = state_names(plant.model.states, nd)
    S = tuple(sp.Symbol(q, real=True) for q in names)
    zhat = S[:na]
    uway = S[na : na + 2 * nd]
    x_prev, ph1_prev, ph2_prev, st1, st2, n_consec, n_faults = S[na + 2 * nd : na + 2 * nd + 7]
    ref0, ref1, ref2, started = S[na + 2 * nd + 7 : na + 2 * nd + 11]
    xn_prev, frozen, recover = S[na + 2 * nd + 11 :]
    rec = recovery_schedule(obs_poles, FAULT_LIMITS)
    y_raw, y_x = Y_SYMBOLS[:3], Y_SYMBOLS[3]
    # measurements relative to the references taken at start-up (placeholders until the end)
    yc0, yc1, yc2 = (sp.Symbol(f"_y{i}_rel", real=True) for i in range(3))
    y3 = (yc0, yc1, yc2)
    x_op = plant.x_op
    y_op = x_op[:3]
    u_pre = op.u
    F = FAULT_LIMITS

    # linear parts on v = [zhat, y3, u_way] with constants
    v = zhat + y3 + uway
    Ge = np.hstack([-Ca, np.eye(3), np.zeros((3, 2 * nd))])
    ge = -y_op
    Gzf = np.hstack([np.eye(na), np.zeros((na, 3 + 2 * nd))]) + M @ Ge
    gzf = M @ ge
    Gdu = -Kz @ Gzf[:n] - np.hstack([np.zeros((2, na + 3)), Ku])
    gdu = -Kz @ gzf[:n]
    e = [_lin(Ge[i], v, float(ge[i])) for i in range(3)]

    # fault tests: conditions on plain expressions of y and s (false for NaN)
    def small(expr: sp.Expr, bound: float) -> sp.Basic:
        return sp.Abs(expr) < sp.Float(bound)

    one, zero = sp.Float(1.0), sp.Float(0.0)
    range_ok = sp.And(
        small(y_raw[0] - sp.Float(y_op[0]), F["x_n_range"]),
        small(y_raw[1] - sp.Float(y_op[1]), F["phi_range"]),
        small(y_raw[2] - sp.Float(y_op[2]), F["phi_range"]),
        small(y_x, F["x_range"]),
    )
    # the tracker's innovation against the stored reference (plain symbols in a condition);
    # no jump test at the first sample, which sets the references
    e0 = e[0].xreplace({yc0: y_raw[0] - ref0})
    e1 = e[1].xreplace({yc1: y_raw[1] - ref1})
    e2 = e[2].xreplace({yc2: y_raw[2] - ref2})
    phi_gate = (F["x_n_gate"] / params["r_1"], F["x_n_gate"] / params["r_2"])
    jump_ok = sp.Or(
        sp.And(small(e0, F["x_n_gate"]), small(e1, phi_gate[0]), small(e2, phi_gate[1])),
        n_consec >= sp.Float(F["reacquire"]),
        started < sp.Float(0.5),
    )
    st_next, st_bad = [], []
    for yph, prev, st, j in ((y_raw[1], ph1_prev, st1, 3), (y_raw[2], ph2_prev, st2, 3)):
        same = small(yph - prev, F["stuck_eps"])
        moving = sp.Abs(zhat[j]) > sp.Float(F["stuck_rate"])
        travel = st + sp.Float(Ts) * sp.Abs(zhat[j])
        st_next.append(sp.Piecewise((travel, sp.And(same, moving)), (st, same), (zero, True)))
        st_bad.append(
            sp.Or(
                sp.And(same, moving, travel >= sp.Float(F["stuck_travel"])),
                sp.And(same, st >= sp.Float(F["stuck_travel"])),
            )
        )
    # the tracker repeats its reading while an encoder's changes: it stopped updating
    same_x = small(y_raw[0] - xn_prev, F["frozen_eps"])
    moving_x = sp.Or(
        sp.Abs(y_raw[1] - ph1_prev) > sp.Float(F["frozen_dphi"]),
        sp.Abs(y_raw[2] - ph2_prev) > sp.Float(F["frozen_dphi"]),
    )
    counts = sp.And(range_ok, same_x, moving_x)  # only valid samples count
    changed_x = sp.And(range_ok, sp.Abs(y_raw[0] - xn_prev) >= sp.Float(F["frozen_eps"]))
    frozen_next = sp.Piecewise((frozen + one, counts), (zero, changed_x), (frozen, True))
    n_frozen = sp.Float(max(1, int(np.ceil(F["frozen_time"] / Ts - 1e-9))))
    frozen_bad = sp.Or(sp.And(counts, frozen + one >= n_frozen), sp.And(same_x, frozen >= n_frozen))
    stuck_enc = sp.Or(*st_bad)
    stuck = sp.Or(stuck_enc, frozen_bad)
    valid = sp.And(range_ok, jump_ok)

    def pick(a: sp.Expr, b: sp.Expr) -> sp.Expr:
        """a on a valid sample, b on a fault (conditions in order, no negation: NaN-safe)."""
        return sp.Piecewise((b, stuck), (a, valid), (b, True))

    bad = pick(zero, one)
    flag = (
        FAULT_BITS["range"] * sp.Piecewise((zero, range_ok), (one, True))
        + FAULT_BITS["jump"] * sp.Piecewise((zero, jump_ok), (one, range_ok), (zero, True))
        + FAULT_BITS["stuck"] * sp.Piecewise((one, stuck_enc), (zero, True))
        + FAULT_BITS["frozen"] * sp.Piecewise((one, frozen_bad), (zero, True))
    )

    # currents
    u_raw = [_lin(Gdu[i], v, float(u_pre[i] + gdu[i])) for i in range(2)]
    if friction_comp is not None:
        # dry-friction compensation: + tau_ci / k_ti tanh(phid_i / v_f) with the estimated speed
        for i, j in ((0, 4), (1, 5)):
            speed = _lin(Gzf[j], v, float(gzf[j]))
            gain = float(friction_comp[i]) / params[f"k_t{i + 1}"]
            u_raw[i] = u_raw[i] + sp.Float(gain) * sp.tanh(speed / sp.Float(FRICTION_SPEED))
    # after a fault the feedback returns through the hold and the ramp (`Recovery`)
    # (full share as a branch of its own: the running loop's linearization does not see it)
    share = sp.Piecewise(
        (one, recover >= sp.Float(rec.cap)), (sp.Max(recover / sp.Float(rec.cap), zero), True)
    )
    u_raw = [sp.Float(u_pre[i]) + share * (u_raw[i] - sp.Float(u_pre[i])) for i in range(2)]
    i1 = sp.Min(sp.Max(u_raw[0], sp.Float(limits["i1_floor"])), sp.Float(limits["i_max"]))
    i2 = sp.Max(sp.Min(u_raw[1], sp.Float(limits["i2_ceiling"])), sp.Float(-limits["i_max"]))
    u = (pick(i1, sp.Float(u_pre[0])), pick(i2, sp.Float(u_pre[1])))
    du = [u[0] - sp.Float(u_pre[0]), u[1] - sp.Float(u_pre[1])]

    # observer: zhat+ = Aa zf + Ba u_applied + Ea_x x + Ea_xd (x - x_prev)/Ts
    e_cart, e_speed = obs.disturbance("x"), obs.disturbance("xd")
    ex = e_cart + e_speed / Ts
    exp_ = -e_speed / Ts
    Hok = Aa @ Gzf
    hok = Aa @ gzf
    Hbad = Aa @ np.hstack([np.eye(na), np.zeros((na, 3 + 2 * nd))])
    if nd:
        Hok[:, na + 3 + 2 * (nd - 1) :] += Ba
        Hbad[:, na + 3 + 2 * (nd - 1) :] += Ba
    s_next: list[sp.Expr] = []
    for i in range(na):
        ok_i = _lin(np.concatenate([Hok[i], [ex[i], exp_[i]]]), v + (y_x, x_prev), float(hok[i]))
        bad_i = _lin(np.concatenate([Hbad[i], [e_cart[i]]]), v + (x_prev,))
        if nd == 0:
            ba, _ = snap_zeros(Ba[i])
            ok_i = ok_i + sp.Float(float(ba[0])) * du[0] + sp.Float(float(ba[1])) * du[1]
        s_next.append(pick(ok_i, bad_i))
    if nd:
        s_next += du + list(uway[: 2 * (nd - 1)])
    s_next += [
        pick(y_x, x_prev),
        sp.Piecewise((y_raw[1], range_ok), (ph1_prev, True)),
        sp.Piecewise((y_raw[2], range_ok), (ph2_prev, True)),
        st_next[0],
        st_next[1],
        pick(zero, n_consec + 1),
        n_faults + bad,
    ]
    # start-up: the first valid sample is the operating point (the encoders count from where
    # the stand rests, and a stand resting elsewhere than the model's x_op gets no step)
    first = sp.And(started < sp.Float(0.5), range_ok)
    ref_now = [
        sp.Piecewise((y_raw[i] - sp.Float(y_op[i]), first), (r, True))
        for i, r in ((0, ref0), (1, ref1), (2, ref2))
    ]
    s_next += [
        *ref_now,
        sp.Piecewise((one, started > sp.Float(0.5)), (one, range_ok), (zero, True)),
        sp.Piecewise((y_raw[0], range_ok), (xn_prev, True)),
        frozen_next,
        pick(
            sp.Min(recover + one, sp.Float(rec.cap)),
            sp.Max(recover - sp.Float(rec.drop), sp.Float(-rec.hold)),
        ),
    ]
    rel = {yc: y_raw[i] - ref_now[i] for i, yc in enumerate((yc0, yc1, yc2))}
    u = tuple(sp.sympify(e).xreplace(rel) for e in u)
    flag = sp.sympify(flag).xreplace(rel)
    bad = sp.sympify(bad).xreplace(rel)
    s_next = [sp.sympify(e).xreplace(rel) for e in s_next]
    s0 = [0.0] * len(S)
    s0[na + 2 * nd + 1] = float(y_op[1])
    s0[na + 2 * nd + 2] = float(y_op[2])
    s0[names.index("x_n_prev")] = float(y_op[0])
    s0[names.index("recover")] = rec.cap
    s_op = list(s0)  # running at the operating point (started): linearize about this, not s0
    s_op[names.index("started")] = 1.0

    info: dict[str, object] = {
        "design": design,
        "design_f_hz": cont.f_hz if cont else None,
        "design_zeta": cont.zeta if cont else None,
        "Ts": Ts,
        "n_delay": nd,
        "lag": plant.lag,
        "F_pre": op.F_pre,
        "u_pre": u_pre.tolist(),
        "x_op": x_op.tolist(),
        "y_op": [*y_op.tolist(), 0.0],
        **limits,
        "K_d": Kaug,
        "K_c": cont.K if cont else None,
        "weights": weights if design == "lqg" else None,
        "feedback_method": how,
        "poles_z": cl_d,
        "poles_s_wanted": cont.placement.wanted if cont else None,
        "feedback_modes": _z_to_modes(cl_d, Ts),
        "observer": "steady-state Kalman filter (current form) with the tip force as a "
        "random-walk state",
        "noise": noise,
        "observer_poles_z": obs_poles,
        "observer_modes": _z_to_modes(obs_poles, Ts),
        "states": plant.model.states,
        "traps": cont.placement.traps if cont else (),
        "s_names": names,
        "s_op": s_op,
        "y_names": Y_NAMES,
        "fault_limits": dict(F),
        "fault_bits": dict(FAULT_BITS),
        "recovery": rec,
        "phi_gate": phi_gate,
    }
    return EmbeddedController(
        Ts=Ts,
        y=Y_SYMBOLS,
        s=S,
        u=u,
        s_next=tuple(s_next),
        s0=tuple(s0),
        s_op=tuple(s_op),
        linear=LinearDesign(plant, disc, obs, nd, u_pre, Kaug, M, P),
        limits=limits,
        info=info,
        fault=(flag, n_faults + bad),
    )
