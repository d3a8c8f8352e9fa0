"""Steps 5-7 of the embedded design as sympy: currents, observer update, start-up.

The linear parts are written on v = [zhat, y_rel, u_way] with float coefficients
(`linear_expr`; coefficients that are rounding residue of exact zeros become exact zeros, so
the structure of the emitted code does not depend on the machine's LAPACK); the fault tests
and the return to feedback come from `cabledamp.control.fault_logic`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from cabledamp.control.discrete_design import LinearDesign
from cabledamp.control.fault_logic import (
    FAULT_LIMITS,
    ONE,
    ZERO,
    FaultInputs,
    FaultLogic,
    ResolutionLimits,
    fault_count,
    fault_logic,
    fault_recover,
    feedback_share,
    recover_next,
)
from cabledamp.core.controller_info import Recovery, StateLayout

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


def linear_expr(coeffs: np.ndarray, syms: tuple[sp.Symbol, ...], const: float = 0.0) -> sp.Expr:
    """sum_i coeffs[i] syms[i] + const with float coefficients (residue zeros dropped)."""
    row, const = snap_zeros(coeffs, const)
    terms = [sp.Float(float(c)) * z for c, z in zip(row, syms, strict=True) if c != 0.0]
    if const != 0.0:
        terms.append(sp.Float(const))
    return sp.Add(*terms) if terms else sp.Float(0.0)


FRICTION_SPEED = 2e-3  # rad/s, speed scale of the smooth sign in the friction compensation


@dataclass(frozen=True, eq=False)
class ControllerPieces:
    """The controller's sympy pieces before the start-up references are substituted."""

    u: tuple[sp.Expr, sp.Expr]
    s_next: list[sp.Expr]
    flag: sp.Expr
    bad: sp.Expr
    ref_now: list[sp.Expr]
    phi_gate: tuple[float, float]


def currents(
    lin: LinearDesign,
    v: tuple[sp.Symbol, ...],
    logic: FaultLogic,
    shares: tuple[sp.Expr, sp.Expr],
    limits: dict[str, float],
    friction: tuple[float, float] | None,
) -> tuple[sp.Expr, sp.Expr]:
    """Step 5: u_pre + share (feedback - u_pre), limited.  On a fault the feedback of the
    predicted state (no measurement update) with the falling share ``shares[1]``: the currents
    fade to the preload over the samples ``recover`` takes to fall, with no step."""
    u_pre = lin.u_pre
    gains = [lin.M, *(lin.M_without or ())]
    raw = [_feedback(lin, v, M, friction) for M in gains]
    Gpred = predicted_map(lin)
    u_pred = [linear_expr(Gpred[i], v) for i in range(2)]
    share, fading = shares
    out = []
    for i in range(2):
        pre = sp.Float(u_pre[i])
        ok = [_limited(pre + share * (r[i] - pre), i, limits) for r in raw]
        bad = _limited(pre + fading * u_pred[i], i, limits)
        without = (ok[1], ok[2], ok[3]) if len(ok) == 4 else None
        out.append(logic.pick(ok[0], bad, without))
    return out[0], out[1]


def _feedback(
    lin: LinearDesign, v: tuple[sp.Symbol, ...], M: np.ndarray, friction: tuple | None
) -> list[sp.Expr]:
    """u_raw of the measurement update with gain M (and the dry-friction compensation)."""
    Gzf, gzf, Gdu, gdu = update_maps(lin, M)
    u_raw = [linear_expr(Gdu[i], v, float(lin.u_pre[i] + gdu[i])) for i in range(2)]
    if friction is not None:
        # dry-friction compensation: + tau_ci / k_ti tanh(phid_i / v_f) with the estimated speed
        for i, j in ((0, 4), (1, 5)):
            speed = linear_expr(Gzf[j], v, float(gzf[j]))
            u_raw[i] = u_raw[i] + sp.Float(float(friction[i])) * sp.tanh(
                speed / sp.Float(FRICTION_SPEED)
            )
    return u_raw


def _limited(u: sp.Expr, i: int, limits: dict[str, float]) -> sp.Expr:
    """Drive i's current within its tension floor and i_max (step 5)."""
    if i == 0:
        return sp.Min(sp.Max(u, sp.Float(limits["i1_floor"])), sp.Float(limits["i_max"]))
    return sp.Max(sp.Min(u, sp.Float(limits["i2_ceiling"])), sp.Float(-limits["i_max"]))


def predicted_map(lin: LinearDesign) -> np.ndarray:
    """u - u_pre = Gpred v: the feedback of the predicted state zhat (no measurement update)
    on v = [zhat, y_rel, u_way]."""
    na = len(lin.observer.states)
    Kza = np.hstack([lin.K_z, np.zeros((2, na - lin.K_z.shape[1]))])
    return np.hstack([-Kza, np.zeros((2, 3)), -lin.K_u])


def update_maps(
    lin: LinearDesign, M: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """zf = Gzf v + gzf (measurement update with gain ``M``, default the design's) and
    u_raw - u_pre = Gdu v + gdu on v = [zhat, y_rel, u_way]."""
    obs, nd = lin.observer, lin.n_delay
    M = lin.M if M is None else M
    na, n = len(obs.states), len(lin.plant.model.states)
    Ge = np.hstack([-obs.C, np.eye(3), np.zeros((3, 2 * nd))])
    ge = -lin.y_op[:3]
    Gzf = np.hstack([np.eye(na), np.zeros((na, 3 + 2 * nd))]) + M @ Ge
    gzf = M @ ge
    Gdu = -lin.K_z @ Gzf[:n] - np.hstack([np.zeros((2, na + 3)), lin.K_u])
    gdu = -lin.K_z @ gzf[:n]
    return Gzf, gzf, Gdu, gdu


def observer_next(
    lin: LinearDesign,
    v: tuple[sp.Symbol, ...],
    logic: FaultLogic,
    du: list[sp.Expr],
    cart: tuple[sp.Symbol, sp.Symbol],
) -> list[sp.Expr]:
    """zhat+ = A_a zf + B_a u_applied + E_ax x + E_axd (x - x_prev) / T_s (zf -> zhat on a
    fault), then the commands on their way shifted."""
    obs, nd, Ts = lin.observer, lin.n_delay, lin.sampled.dt
    Aa, Ba = obs.A, obs.B
    na = len(obs.states)
    y_x, x_prev = cart
    e_cart, e_speed = obs.disturbance("x"), obs.disturbance("xd")
    ex, exp_ = e_cart + e_speed / Ts, -e_speed / Ts
    Hbad = Aa @ np.hstack([np.eye(na), np.zeros((na, 3 + 2 * nd))])
    # the updates: with every sensor, without encoder 1, 2, both, and the restart
    maps = [update_maps(lin, M)[:2] for M in (lin.M, *(lin.M_without or ()))]
    maps.append(restart_map(lin))
    H = [(Aa @ G, Aa @ g) for G, g in maps]
    if nd:
        for Hk, _ in H:
            Hk[:, na + 3 + 2 * (nd - 1) :] += Ba
        Hbad[:, na + 3 + 2 * (nd - 1) :] += Ba
    out: list[sp.Expr] = []
    for i in range(na):
        rows = [
            linear_expr(np.concatenate([Hk[i], [ex[i], exp_[i]]]), v + (y_x, x_prev), float(h[i]))
            for Hk, h in H
        ]
        bad_i = linear_expr(np.concatenate([Hbad[i], [e_cart[i]]]), v + (x_prev,))
        if nd == 0:
            ba, _ = snap_zeros(Ba[i])
            push = sp.Float(float(ba[0])) * du[0] + sp.Float(float(ba[1])) * du[1]
            rows = [r + push for r in rows]
        without = (rows[1], rows[2], rows[3]) if len(rows) == 5 else None
        out.append(logic.pick(rows[0], bad_i, without, reset=rows[-1]))
    way = v[na + 3 :]
    return out + (du + list(way[: 2 * (nd - 1)]) if nd else [])


def restart_map(lin: LinearDesign) -> tuple[np.ndarray, np.ndarray]:
    """zf = Gre v + gre after a long run of faults: the measured positions as they are read,
    every speed, the tip force and the lag states zero (the old estimate is not trusted)."""
    obs, nd = lin.observer, lin.n_delay
    na = len(obs.states)
    G = np.zeros((na, na + 3 + 2 * nd))
    g = np.zeros(na)
    for j, q in enumerate(("x_n", "phi1", "phi2")):
        G[obs.states.index(q), na + j] = 1.0
        g[obs.states.index(q)] = -lin.y_op[j]
    return G, g


def controller_pieces(
    lin: LinearDesign,
    layout: StateLayout,
    S: tuple[sp.Symbol, ...],
    y_rel: tuple[sp.Symbol, sp.Symbol, sp.Symbol],
    rec: Recovery,
    limits: dict[str, float],
    friction: tuple[float, float] | None,
    phi_gate: tuple[float, float],
    resolution: ResolutionLimits,
) -> ControllerPieces:
    """Steps 4-7 as sympy on (y, s), the measurements relative to placeholders ``y_rel``."""
    st = dict(zip(layout.names, S, strict=True))
    y_raw, y_x = Y_SYMBOLS[:3], Y_SYMBOLS[3]
    y_op = lin.y_op[:3]
    v = S[layout.estimate] + y_rel + S[layout.way]
    e = [linear_expr(row, v, float(c)) for row, c in zip(*innovation_map(lin), strict=True)]
    refs = [st["x_n_ref"], st["phi1_ref"], st["phi2_ref"]]
    e0, e1, e2 = (e[i].xreplace({y_rel[i]: y_raw[i] - refs[i]}) for i in range(3))
    logic = fault_logic(
        FaultInputs(
            y=Y_SYMBOLS,
            states=st,
            tip_estimate=S[layout.index("zhat_x_n")],
            innovation=(e0, e1, e2),
            y_op=(float(y_op[0]), float(y_op[1]), float(y_op[2])),
            phi_gate=phi_gate,
            resolution=resolution,
        )
    )
    fading = feedback_share(fault_recover(st["recover"], rec), rec)
    shares = (feedback_share(st["recover"], rec), fading)
    u = currents(lin, v, logic, shares, limits, friction)
    du = [u[i] - sp.Float(lin.u_pre[i]) for i in range(2)]
    bad = logic.pick(ZERO, ONE)
    nxt = logic.next_states
    s_next = observer_next(lin, v, logic, du, (y_x, st["x_prev"]))
    s_next += [logic.pick(y_x, st["x_prev"]), nxt["phi1_prev"], nxt["phi2_prev"]]
    # the counters stay exact in float: the consecutive faults stop at the count that opens
    # the jump gate (only ">= reacquire" is asked), the fault count at FAULT_COUNT_CAP
    consec = sp.Min(st["n_consec"] + ONE, sp.Float(FAULT_LIMITS["reacquire"]))
    s_next += [nxt["xn_at_phi1"], nxt["xn_at_phi2"], logic.pick(ZERO, consec)]
    s_next.append(fault_count(st["n_faults"], bad))
    left_out = logic.pick(ZERO, ZERO, (ONE, ONE, ONE))  # a valid sample, an encoder stuck
    s_next.append(st["n_stuck"] + left_out)
    # start-up: the first valid sample is the operating point (the encoders count from where
    # the stand rests, and a stand resting elsewhere than the model's x_op gets no step)
    first = sp.And(st["started"] < sp.Float(0.5), logic.range_ok)
    ref_now = [
        sp.Piecewise((y_raw[i] - sp.Float(y_op[i]), first), (refs[i], True)) for i in range(3)
    ]
    started = sp.Piecewise(
        (ONE, st["started"] > sp.Float(0.5)), (ONE, logic.range_ok), (ZERO, True)
    )
    s_next += [*ref_now, started, nxt["x_n_prev"], nxt["phi1_at_xn"], nxt["phi2_at_xn"]]
    s_next += [nxt["same1"], nxt["same2"], nxt["same_x_n"]]
    s_next.append(recover_next(logic, st["recover"], rec))
    return ControllerPieces(u, s_next, logic.flag, bad, ref_now, phi_gate)


def innovation_map(lin: LinearDesign) -> tuple[np.ndarray, np.ndarray]:
    """e = Ge v + ge = y_rel - y_op - C zhat on v = [zhat, y_rel, u_way]."""
    obs, nd = lin.observer, lin.n_delay
    return np.hstack([-obs.C, np.eye(3), np.zeros((3, 2 * nd))]), -lin.y_op[:3]


def initial_states(layout: StateLayout, y_op: np.ndarray, rec: Recovery) -> tuple[list, list]:
    """s0 (at rest, not started) and s_op (running at the operating point: linearize here)."""
    s0 = [0.0] * len(layout.names)
    s0[layout.index("phi1_prev")] = float(y_op[1])
    s0[layout.index("phi2_prev")] = float(y_op[2])
    s0[layout.index("x_n_prev")] = float(y_op[0])
    s0[layout.index("phi1_at_xn")] = float(y_op[1])
    s0[layout.index("phi2_at_xn")] = float(y_op[2])
    s0[layout.index("recover")] = rec.cap
    s_op = list(s0)
    s_op[layout.index("started")] = 1.0
    return s0, s_op
