"""State-feedback designs of Sec. 3 and 4: pole placement on the linearized stand.

The linear models are taken numerically from the model value (the CasADi Jacobians of Eqs.
(1)-(6), `cabledamp.numerics.casadi_functions.linearization`) at an operating point:

* torque mode (Eq. (35) in physical coordinates): the six states
  z = [x_n, phi1, phi2, xd_n, phid1, phid2] with the currents [i1, i2] as inputs;
* position mode (Eq. (31) in physical coordinates): the x_n row only, the drive angles
  phi1, phi2 as (kinematic) inputs.  The cable damping feeds phid_i, so the second state is
  q = xd_n - D_phi phi - D_x x (the realization the paper's (31) uses, in metres per second),
  which keeps the model proper:  x_n' = q + D_phi phi + D_x x.

Pole placement is the robust assignment of Kautsky, Nichols and Van Dooren [46] as extended by
Tits and Yang (`scipy.signal.place_poles(method="YT")`; KNV0 refuses complex poles).  Two traps
of this stand are detected and handled, and every `Placement` says what happened:

1. Scaling.  The torque-mode matrices mix entries from 1 to 2e5 (N/m over kg against rad/s);
   YT on the raw pair does not converge (scipy warns, rtol ~ 1).  The states are balanced by a
   diagonal similarity T = diag(2^k) (`scipy.linalg.matrix_balance`, exact in floating point),
   the gain is placed on (T^-1 A T, T^-1 B) and mapped back, K = K_b T^-1.
2. Rank.  In the linear position-mode model both cables act along the same direction: B_phi
   of Eq. (31) has rank 1 and `place_poles` refuses it.  The gain is placed on an orthonormal
   basis Q of range(B) (B = Q R, from the SVD) and mapped back with the minimum-norm
   K = R^+ K_Q, so that B K = Q K_Q.

Every placed pole is verified against the request (relative error after matching).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.signal as sig

from cabledamp.control.models import LinearModel, PositionModel
from cabledamp.core.errors import InputError
from cabledamp.core.params import Params, controller_setting
from cabledamp.derivation.effects import param_values
from cabledamp.derivation.model import Model, paper_model
from cabledamp.derivation.modes import modes_of_eigenvalues
from cabledamp.numerics.casadi_functions import linearization
from cabledamp.numerics.simulate import equilibrium, preload_currents


# Sec. 3 and 4: the three designs of the paper (frequencies in Hz, common damping ratio)
@dataclass(frozen=True)
class DesignSpec:
    """One of the paper's designs as stated: its model, pole frequencies and damping ratio."""

    mode: str  # "position" (31) or "torque" (35)
    f_hz: tuple[float, ...]
    zeta: float
    where: str


DESIGNS: dict[str, DesignSpec] = {
    "K_place1": DesignSpec(mode="position", f_hz=(30.0,), zeta=0.8, where="Sec. 3.1 (34)"),
    "K_place2": DesignSpec(mode="torque", f_hz=(30.0, 80.0, 90.0), zeta=0.8, where="Sec. 3.2 (38)"),
    "experiment": DesignSpec(mode="torque", f_hz=(30.0, 35.0, 40.0), zeta=0.5, where="Sec. 4"),
}

STATE_NAMES: tuple[str, ...] = ("x_n", "phi1", "phi2", "xd_n", "phid1", "phid2")
POSITION_STATE_NAMES: tuple[str, ...] = ("x_n", "q")
POLE_TOL = 1e-6  # relative error allowed between a placed and a requested pole


def design_poles(f_hz: tuple[float, ...] | list[float], zeta: float) -> np.ndarray:
    """Complex-conjugate pole pairs s = -zeta w +- j w sqrt(1 - zeta^2), w = 2 pi f."""
    if not 0.0 < zeta < 1.0:
        raise ValueError(f"damping ratio must lie in (0, 1), got {zeta}")
    out: list[complex] = []
    for f in f_hz:
        w = 2.0 * np.pi * float(f)
        wd = w * np.sqrt(1.0 - zeta**2)
        out += [complex(-zeta * w, wd), complex(-zeta * w, -wd)]
    return np.array(out)


# oscillatory modes {f_hz, zeta} of a pole set, sorted by frequency (one per pair)
modal = modes_of_eigenvalues


def match_error(achieved: np.ndarray, wanted: np.ndarray) -> float:
    """Largest relative distance from each wanted pole to its (greedily matched) achieved pole."""
    left = list(np.asarray(achieved, complex))
    worst = 0.0
    for p in sorted(np.asarray(wanted, complex), key=lambda z: (-abs(z), z.imag)):
        j = int(np.argmin([abs(a - p) for a in left]))
        worst = max(worst, abs(left.pop(j) - p) / max(abs(p), 1e-300))
    return worst


# --------------------------------------------------------------------------------------
# operating point and linear models
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class OperatingPoint:
    """Rest state x, currents u and disturbances d = [x, xd, w] the models are linearized at."""

    x: np.ndarray
    u: np.ndarray
    d: np.ndarray
    F_pre: float


def operating_point(params: Params, F_pre: float | None = None) -> OperatingPoint:
    """The preloaded rest state of Eqs. (1)-(6) (F_pre = 0: the unloaded stand at the origin)."""
    F = controller_setting(params, "F_pre") if F_pre is None else float(F_pre)
    u = preload_currents(params, F)
    d = np.zeros(3)
    x = np.zeros(6) if F == 0.0 else equilibrium(paper_model(), params, u, d)
    return OperatingPoint(np.asarray(x, float), u, d, F)


def linearized(model: Model, params: Params, x: np.ndarray, u: np.ndarray) -> LinearModel:
    """The Jacobians of a model value (Eqs. (1)-(6) with its effects) at (x, u, d = 0).

    Inputs the currents, disturbances [x, xd, w], output x_n; names from the model value.
    """
    d = np.zeros(len(model.disturbances))
    A, B, E = (np.array(M) for M in linearization(model)(x, u, d, param_values(model, params)))
    C = np.zeros((1, A.shape[0]))
    C[0, 0] = 1.0
    return LinearModel(
        A,
        B,
        E,
        C,
        states=tuple(str(q) for q in model.states),
        inputs=tuple(str(q) for q in model.inputs),
        disturbances=tuple(str(q) for q in model.disturbances),
        outputs=("x_n",),
    )


def torque_mode(params: Params, op: OperatingPoint | None = None) -> LinearModel:
    """Eq. (35) in physical coordinates: A (6x6), B (6x2, [i1, i2]), E (6x3, [x, xd, w])."""
    op = operating_point(params) if op is None else op
    return linearized(paper_model(), params, op.x, op.u)


def position_mode(torque: LinearModel) -> PositionModel:
    """Eq. (31) in physical coordinates from the torque-mode Jacobians (the x_n row).

    xdd_n = a_x x_n + a_v xd_n + K_phi phi + D_phi phid + e_x x + D_x xd + e_w w; with
    q = xd_n - D_phi phi - D_x x the state [x_n, q] has
    A1 = [[0, 1], [a_x, a_v]], B_phi = [D_phi; a_v D_phi + K_phi], B_x = [D_x; a_v D_x + e_x],
    B_w = [0; e_w].
    """
    A = torque.A
    r = torque.states.index("xd_n")  # the x_n row of the second-order model
    x_n, xd_n = torque.states.index("x_n"), r
    phi = [torque.states.index(q) for q in ("phi1", "phi2")]
    phid = [torque.states.index(q) for q in ("phid1", "phid2")]
    a_x, a_v = A[r, x_n], A[r, xd_n]
    K_phi, D_phi = A[r, phi], A[r, phid]
    e_x, D_x, e_w = (torque.disturbance(q)[r] for q in ("x", "xd", "w"))
    A1 = np.array([[0.0, 1.0], [a_x, a_v]])
    B_phi = np.vstack([D_phi, a_v * D_phi + K_phi])
    B_x = np.array([[D_x], [a_v * D_x + e_x]])
    B_w = np.array([[0.0], [e_w]])
    return PositionModel(
        A1,
        B_phi,
        np.hstack([B_x, B_w]),
        np.array([[1.0, 0.0]]),
        states=POSITION_STATE_NAMES,
        inputs=("phi1", "phi2"),
        disturbances=("x", "w"),
        outputs=("x_n",),
        D_phi=D_phi,
        D_x=float(D_x),
        torque=torque,
    )


# --------------------------------------------------------------------------------------
# pole placement with the two traps handled
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Placement:
    """A placed gain K (u = -K z), the poles it achieves and what was done to get there."""

    K: np.ndarray
    wanted: np.ndarray
    achieved: np.ndarray
    rel_error: float
    rank_B: int
    balanced: bool
    scaling: np.ndarray
    rtol: float
    nb_iter: int
    traps: tuple[str, ...] = field(default_factory=tuple)

    @property
    def ok(self) -> bool:
        """Every requested pole placed within POLE_TOL (relative)."""
        return self.rel_error <= POLE_TOL


@dataclass(frozen=True)
class _YT:
    """What `place` uses of scipy's place_poles result (YT method)."""

    gain_matrix: np.ndarray
    rtol: float
    nb_iter: int


def _place_yt(A: np.ndarray, B: np.ndarray, poles: np.ndarray) -> tuple[_YT, list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = sig.place_poles(A, B, poles, method="YT", rtol=1e-6, maxiter=100)
    yt = _YT(res.gain_matrix, float(res.rtol), int(res.nb_iter))
    return yt, [str(w.message).replace("\n", " ") for w in caught]


def place(A: np.ndarray, B: np.ndarray, poles: np.ndarray) -> Placement:
    """Robust pole assignment [46] (YT) with rank reduction and balancing; poles verified.

    Tries the raw pair first, so that the traps are observed rather than assumed; falls back
    to the orthonormal basis of range(B) when B is rank deficient and to the balanced pair
    when YT does not converge or misses a pole.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    poles = np.asarray(poles, complex)
    traps: list[str] = []
    U, sv, Vt = np.linalg.svd(B, full_matrices=False)
    rank = int(np.sum(sv > sv[0] * 1e-10)) if sv.size and sv[0] > 0 else 0
    if rank == 0:
        raise ValueError("B is zero: nothing to place")
    Q, R = B, np.eye(B.shape[1])
    if rank < B.shape[1]:
        try:
            sig.place_poles(A, B, poles, method="YT")
            refused = "accepted it"
        except ValueError as exc:
            refused = f"refuses it ({exc})"
        traps.append(
            f"rank: B has rank {rank} < {B.shape[1]} inputs (singular values "
            f"{', '.join(f'{v:.3g}' for v in sv)}); place_poles {refused}; placed on an "
            f"orthonormal basis of range(B) and mapped back with K = R^+ K_Q"
        )
        Q = U[:, :rank]
        R = sv[:rank, None] * Vt[:rank]

    def finish(KQ: np.ndarray, balanced: bool, scale: np.ndarray, res: _YT) -> Placement:
        K = np.linalg.pinv(R) @ KQ
        achieved = np.linalg.eigvals(A - B @ K)
        return Placement(
            K=K,
            wanted=poles,
            achieved=achieved,
            rel_error=match_error(achieved, poles),
            rank_B=rank,
            balanced=balanced,
            scaling=scale,
            rtol=res.rtol,
            nb_iter=res.nb_iter,
            traps=tuple(traps),
        )

    raw = None
    try:
        res, msgs = _place_yt(A, Q, poles)
        raw = finish(res.gain_matrix, False, np.ones(A.shape[0]), res)
    except (ValueError, np.linalg.LinAlgError) as exc:
        msgs = [f"failed: {exc}"]
    if raw is not None and raw.ok and not msgs:
        return raw
    scale = sla.matrix_balance(A, permute=False, separate=True)[1][0]
    Ab = A / scale[:, None] * scale[None, :]
    Qb = Q / scale[:, None]
    res_b, msgs_b = _place_yt(Ab, Qb, poles)
    bal = finish(res_b.gain_matrix / scale[None, :], True, scale, res_b)
    raw_note = (
        f"raw YT: {'; '.join(msgs) or 'converged'}"
        + (f", worst pole error {raw.rel_error:.2g}" if raw is not None else "")
        + (f", rtol {raw.rtol:.3g} after {raw.nb_iter} iterations" if raw is not None else "")
    )
    bal_note = (
        f"balanced with T = diag(2^k), exponents "
        f"{[int(np.log2(s)) for s in scale]}: YT rtol {bal.rtol:.3g} after {bal.nb_iter} "
        f"iterations{', ' + '; '.join(msgs_b) if msgs_b else ''}, worst pole error "
        f"{bal.rel_error:.2g}; gain mapped back K = K_b T^-1"
    )
    traps.append(f"scaling: {raw_note}; {bal_note}")
    best = bal if raw is None or bal.rel_error <= raw.rel_error else raw
    return Placement(**{**best.__dict__, "traps": tuple(traps)})


# --------------------------------------------------------------------------------------
# the paper's designs
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Design:
    """One of the paper's state-feedback designs on its linear model."""

    name: str
    mode: str
    where: str
    f_hz: tuple[float, ...]
    zeta: float
    model: LinearModel  # torque mode (35), or a PositionModel (31)
    placement: Placement

    @property
    def K(self) -> np.ndarray:
        """The gain, u = u_op - K (z - z_op) (currents in A, or drive angles in rad)."""
        return self.placement.K

    @property
    def A_cl(self) -> np.ndarray:
        """A - B K."""
        return self.model.A - self.model.B @ self.K

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the design model's states."""
        return POSITION_STATE_NAMES if self.mode == "position" else STATE_NAMES


def design(
    params: Params,
    name: str,
    op: OperatingPoint | None = None,
    f_hz: tuple[float, ...] | None = None,
    zeta: float | None = None,
) -> Design:
    """Place one of `DESIGNS` (optionally with other frequencies / damping) at op."""
    if name not in DESIGNS:
        raise InputError("<design>", name, f"unknown design; choose one of {', '.join(DESIGNS)}")
    spec = DESIGNS[name]
    f = tuple(spec.f_hz) if f_hz is None else tuple(f_hz)
    z = float(spec.zeta) if zeta is None else float(zeta)
    torque = torque_mode(params, op)
    model = position_mode(torque) if spec.mode == "position" else torque
    placement = place(model.A, model.B, design_poles(f, z))
    if not placement.ok:
        raise RuntimeError(
            f"{name}: placed poles miss the request by {placement.rel_error:.3g} (relative)"
        )
    return Design(name, spec.mode, spec.where, f, z, model, placement)


def all_designs(params: Params, op: OperatingPoint | None = None) -> dict[str, Design]:
    """K_place1, K_place2 and the experiment's design at the (preloaded) operating point."""
    op = operating_point(params) if op is None else op
    return {name: design(params, name, op) for name in DESIGNS}


def place_matching(
    A: np.ndarray, B: np.ndarray, poles: np.ndarray, V_target: np.ndarray
) -> tuple[np.ndarray, float, float]:
    """Parametric eigenstructure assignment: the poles, eigenvectors nearest to V_target.

    For each pole l_j the achievable eigenvectors span the first n rows of
    N_j = null([A - l_j I, B]); the target v_j is projected on that span (least squares in the
    balanced coordinates), giving (v_j, w_j) with A v_j + B w_j = l_j v_j, hence
    K = -W V^-1 and (A - B K) v_j = l_j v_j.  Conjugate poles with conjugate targets give a
    real K.  Returns K, the verified relative pole error and cond(V).
    """
    n = A.shape[0]
    scale = sla.matrix_balance(A, permute=False, separate=True)[1][0]
    Ab = A / scale[:, None] * scale[None, :]
    Bb = B / scale[:, None]
    Vt = np.asarray(V_target, complex) / scale[:, None]
    V, W = [], []
    for j, lam in enumerate(np.asarray(poles, complex)):
        N = sla.null_space(np.hstack([Ab - lam * np.eye(n), Bb]))
        a = np.linalg.lstsq(N[:n], Vt[:, j], rcond=None)[0]
        V.append(N[:n] @ a)
        W.append(N[n:] @ a)
    Vm, Wm = np.array(V).T, np.array(W).T
    cond = float(np.linalg.cond(Vm))
    Kb = -Wm @ np.linalg.inv(Vm)
    K = np.real(Kb) / scale[None, :]
    err = match_error(np.linalg.eigvals(A - B @ K), poles)
    return K, err, cond
