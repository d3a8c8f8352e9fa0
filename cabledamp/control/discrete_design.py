"""Steps 2-4 of the embedded design: the sampled plant, the delay, the feedback, the observer.

The torque-mode model (Eq. (35), physical coordinates) with zero-order-held inputs is
discretized exactly at T_s (`scipy.signal.cont2discrete`, "zoh"); the n_delay commands on their
way to the drives augment it; the feedback is the discrete LQR of the augmented model or the
discrete equivalent of a continuous pole placement (Sec. 3.2), with the delay compensated by
prediction; the observer is a steady-state Kalman filter in current form with the tip force as
a state.  `cabledamp.control.embedded` assembles the controller from these.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.signal as sig

from cabledamp.control import design as cd
from cabledamp.control.models import LinearModel

MEASURED: tuple[str, ...] = ("x_n", "phi1", "phi2")  # the states the stand measures

# noise model of the Kalman design (1-sigma); the sensors' entries come from the parameter
# file (`Sensors.error_sigma`: noise and quantization), the current-loop error and the tip
# force's change from ``sigma_i`` and ``sigma_dw``
NOISE_DEFAULTS: dict[str, float] = {
    "sigma_xn": 1e-5,  # m, laser-tracker tip position
    "sigma_phi1": 1e-5,  # rad, drive-1 angle
    "sigma_phi2": 1e-5,  # rad, drive-2 angle
    "sigma_dw": 0.2,  # N, change of the unmeasured tip force per sample (random walk)
    "sigma_i": 0.1,  # A, current-loop error per sample
}

# LQR weights of the default design: J = sum q_x x_n^2 + q_v xd_n^2 + r (di1^2 + di2^2)
LQR_WEIGHTS: dict[str, float] = {"q_x": 1e8, "q_v": 1e3, "r": 1.0}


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


# Riccati recursion steps after scipy's solution, which is off by 1e-10 to 1e-9 relative on
# these stands, differently on another machine (another BLAS kernel); the recursion contracts
# the error (by the squared closed-loop poles a step) to the last digits
RICCATI_STEPS = 200


def kalman_gain(
    obs: LinearModel, noise: dict[str, float], keep: tuple[int, ...] = (0, 1, 2)
) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state Kalman filter (current form) on the observer model: gain M and prior P;
    ``keep``: the measured channels [x_n, phi1, phi2] it uses (M's other columns zero).

    scipy's `solve_discrete_are`: python-control's dlqe refuses valid stands (its symmetry test
    of G Q G^T allows one eps absolute, less than the product's rounding on some stands).
    """
    n = len(obs.states)
    G = np.hstack([obs.B, np.eye(n)[:, [obs.states.index("w")]]])  # current errors, dw
    Qn = np.diag([noise["sigma_i"] ** 2, noise["sigma_i"] ** 2, noise["sigma_dw"] ** 2])
    Qd = G @ Qn @ G.T
    sig = np.array([noise["sigma_xn"], noise["sigma_phi1"], noise["sigma_phi2"]])[list(keep)]
    Rn = np.diag(sig**2)
    C = obs.C[list(keep)]
    P = sla.solve_discrete_are(obs.A.T, C.T, Qd, Rn)
    for _ in range(RICCATI_STEPS):  # refined by the recursion (contracting), a fixed count
        S = C @ P @ C.T + Rn
        P = obs.A @ (P - P @ C.T @ np.linalg.solve(S, C @ P)) @ obs.A.T + Qd
        P = 0.5 * (P + P.T)
    M = np.zeros((n, obs.C.shape[0]))
    M[:, list(keep)] = P @ C.T @ np.linalg.inv(C @ P @ C.T + Rn)
    return M, P


def z_to_modes(z: np.ndarray, Ts: float) -> list[dict[str, float]]:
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


def lqr_gain(
    Aaug: np.ndarray,
    Baug: np.ndarray,
    n: int,
    weights: dict[str, float],
    refine: int = RICCATI_STEPS,
) -> np.ndarray:
    """Discrete LQR of the delay-augmented model (tip position, tip speed and current weights).

    scipy, not python-control's dlqr: dlqr's gain (scipy.linalg.solve) differs in the last digit;
    ``refine`` Riccati recursion steps after it (0: scipy's solution as it is, for a search).
    """
    Q = np.zeros_like(Aaug)
    Q[0, 0] = weights["q_x"]
    Q[3, 3] = weights["q_v"]
    R = weights["r"] * np.eye(2)
    X = sla.solve_discrete_are(Aaug, Baug, Q, R)
    for _ in range(refine):
        K = np.linalg.solve(R + Baug.T @ X @ Baug, Baug.T @ X @ Aaug)
        X = Aaug.T @ X @ (Aaug - Baug @ K) + Q
        X = 0.5 * (X + X.T)
    return np.linalg.solve(R + Baug.T @ X @ Baug, Baug.T @ X @ Aaug)


def controller_matrices(
    lin: LinearDesign,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C, D) of the controller without limits and faults, y_dev -> u_dev.

    State [zhat, what, commands on their way]; input the measured [x_n, phi1, phi2]
    deviations (cart at rest); output the commanded current deviations; current form (D != 0).
    """
    Aa, Ba, Ca, M = lin.observer.A, lin.observer.B, lin.observer.C, lin.M
    nd, na = lin.n_delay, lin.observer.A.shape[0]
    Fz, Fy = np.eye(na) - M @ Ca, M
    Kza = np.hstack([lin.K_z, np.zeros((2, 1))])
    # u = -Kza (Fz zhat + Fy y) - Ku way
    Cc = np.hstack([-Kza @ Fz, -lin.K_u]) if nd else -Kza @ Fz
    Dc = -Kza @ Fy
    N = na + 2 * nd
    Ac = np.zeros((N, N))
    Bc = np.zeros((N, 3))
    Ac[:na, :na] = Aa @ Fz
    Bc[:na] = Aa @ Fy
    if nd:
        Ac[:na, na + 2 * (nd - 1) :] += Ba
        Ac[na : na + 2] = Cc
        Bc[na : na + 2] = Dc
        for j in range(1, nd):
            Ac[na + 2 * j : na + 2 * j + 2, na + 2 * (j - 1) : na + 2 * j] = np.eye(2)
    else:
        Ac[:na] += Ba @ Cc
        Bc[:na] += Ba @ Dc
    return Ac, Bc, Cc, Dc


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
    # the gains without encoder 1, without encoder 2, without both (stuck encoders left out of
    # the update)
    M_without: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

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
