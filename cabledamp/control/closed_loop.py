"""Closed-loop simulation on the nonlinear model value, Eqs. (1)-(6) with any effects.

Two loops, both integrated with CasADi's fixed-step RK4 (`rk4_step` of `plant_ode`), the whole
run unrolled by ``mapaccum`` so that a second of simulated time costs milliseconds:

(a) `simulate_state_feedback`: the ideal continuous state feedback of a `control_design.Design`
    - torque mode: i = i_pre - K (z - z_op), every state measured, no sampling;
    - position mode: the drive angles follow phi = phi_op - K ([x_n, q] - [x_n, q]_op)
      kinematically (Fig. 12), q = xd_n - D_phi phi - D_x x.  Then phid depends on xdd_n, which
      depends on phid through the cable damping: the algebraic loop is solved in the ODE by
      Newton iterations (exact after one while no cable is slack).
(b) `simulate_embedded`: the discrete controller of `derivation.embedded_controller` at T_s -
    measure y = [x_n, phi1, phi2, x] at t_k (x_n delayed where the model has a measurement
    delay), one controller step (the sympy expressions translated to CasADi, the same path
    the code generator takes); the current commanded at t_k reaches the drives ``io_delay``
    samples later (default the parameter ``n_delay``, the delay the controller is designed
    for) and is held (ZOH) over its sample while the plant takes ``substeps`` RK4 steps with
    the tip force at each substep's midpoint.  Until the first command arrives the drives
    carry the preload.

The tip force and cart motion are given as functions of time, w(t) and x(t) (vectorized).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from cabledamp.control import design as cd
from cabledamp.control.embedded import EmbeddedController
from cabledamp.control.models import PositionModel
from cabledamp.core.params import Params
from cabledamp.derivation.effects import build_model, param_values
from cabledamp.derivation.model import Model
from cabledamp.numerics.casadi_functions import plant_ode, recorded_map, rk4_step
from cabledamp.numerics.controller_functions import controller_function
from cabledamp.numerics.simulate import Trajectory, cable_forces, equilibrium

Signal = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class LoopResult:
    """Plant states on the sample grid t, the currents held over each sample, the cable forces."""

    traj: Trajectory
    u: np.ndarray  # N x 2 currents (last row repeats the one before), A
    forces: np.ndarray  # N x 2 cable tensions F_1, F_2, N
    w: np.ndarray  # N tip force at the sample instants, N
    s: np.ndarray | None = None  # N x ns controller states (embedded loop only)

    @property
    def t(self) -> np.ndarray:
        """Sample instants."""
        return self.traj.t

    @property
    def x_n(self) -> np.ndarray:
        """Beam-tip position."""
        return self.traj["x_n"]


def _d_grid(t0: np.ndarray, h: float, n_sub: int, w: Signal, x_cart: Signal | None) -> np.ndarray:
    """Disturbances [x, xd, w] at every substep midpoint: shape (3 n_sub, N)."""
    mids = t0[None, :] + (np.arange(n_sub)[:, None] + 0.5) * h
    flat = mids.T.ravel()
    wv = np.asarray(w(flat), float)
    if x_cart is None:
        xv = np.zeros_like(flat)
        xdv = np.zeros_like(flat)
    else:
        eps = 1e-6 * h
        xv = np.asarray(x_cart(flat), float)
        xdv = (np.asarray(x_cart(flat + eps)) - np.asarray(x_cart(flat - eps))) / (2 * eps)
    d = np.stack([xv, xdv, wv], axis=1).reshape(len(t0), n_sub * 3)
    return d.T


def _rest_state(model: Model, params: Params, u0: np.ndarray) -> np.ndarray:
    return equilibrium(model, params, u0)


_STEP_CACHE: dict[int, tuple[EmbeddedController, ca.Function]] = {}


def _controller_step(ctrl: EmbeddedController) -> ca.Function:
    """The controller's CasADi step, translated once per controller (a few kept)."""
    hit = _STEP_CACHE.get(id(ctrl))
    if hit is not None and hit[0] is ctrl:
        return hit[1]
    if len(_STEP_CACHE) >= 8:
        _STEP_CACHE.pop(next(iter(_STEP_CACHE)))
    fn = controller_function(ctrl).step
    _STEP_CACHE[id(ctrl)] = (ctrl, fn)
    return fn


def simulate_embedded(
    params: Params,
    ctrl: EmbeddedController,
    n_samples: int,
    w: Signal,
    x_cart: Signal | None = None,
    substeps: int = 4,
    model: Model | None = None,
    meas_noise: np.ndarray | None = None,
    io_delay: int | None = None,
    meas_override: tuple[np.ndarray, np.ndarray] | None = None,
) -> LoopResult:
    """The discrete controller at T_s on the nonlinear plant for n_samples samples.

    The controller sees x_n as recorded (the model's output map of the tip position, delayed
    where the model has a measurement delay).  ``meas_noise`` (n_samples x 3) is added to the
    measured [x_n, phi1, phi2] it sees (sensor noise); the returned states are the true ones.
    ``meas_override`` = (values, mask), both n_samples x 4, replaces the measured y where mask
    is true (sensor faults: NaN, +-inf, jumps, a frozen encoder).  ``io_delay``: samples from
    the controller's output to the drives (default the controller's ``n_delay``).
    ``LoopResult.u`` holds the currents the drives receive.
    """
    model = build_model(params) if model is None else model
    nio = ctrl.n_delay if io_delay is None else int(io_delay)
    Ts = ctrl.Ts
    nx, ns = len(model.states), len(ctrl.s)
    tau = float(params[str(model.output_delays["x_n"])]) if "x_n" in model.output_delays else 0.0
    D = tau / Ts
    n0 = int(np.floor(D))
    frac = D - n0
    nb = n0 + 1 if tau > 0 else 0  # past x_n samples kept for the delayed measurement

    ode = plant_ode(model)
    step1 = rk4_step(ode, 1)
    ctl = _controller_step(ctrl)
    X = ca.SX.sym("X", nx + ns + nb + 2 * nio)
    dk = ca.SX.sym("dk", 3 * substeps)
    xk = ca.SX.sym("xk")
    nk = ca.SX.sym("nk", 3)
    ov = ca.SX.sym("ov", 4)  # measurement overrides
    om = ca.SX.sym("om", 4)  # 1 where the override applies
    p = ca.SX.sym("p", len(model.params))
    xp, s = X[:nx], X[nx : nx + ns]
    buf, way = X[nx + ns : nx + ns + nb], X[nx + ns + nb :]
    if nb:
        hist = ca.vertcat(xp[0], buf)
        xn_meas = (1 - frac) * hist[n0] + frac * hist[n0 + 1]
    else:
        xn_meas = xp[0]
    # the tracker's reading: the output map of the (delayed) tip position, then its noise
    xn_meas = recorded_map(model, xn_meas, p)
    y_true = ca.vertcat(xn_meas + nk[0], xp[1] + nk[1], xp[2] + nk[2], xk)
    y = ca.vertcat(*[ca.if_else(om[i] > 0.5, ov[i], y_true[i]) for i in range(4)])
    u_cmd, s_next = ctl(y, s)
    u = way[2 * (nio - 1) :] if nio else u_cmd
    way_next = ca.vertcat(u_cmd, way[: 2 * (nio - 1)]) if nio else ca.SX(0, 1)
    h = Ts / substeps
    z = xp
    for j in range(substeps):
        z = step1(z, u, dk[3 * j : 3 * j + 3], p, h)
    buf_next = ca.vertcat(xp[0], buf[: nb - 1]) if nb else ca.SX(0, 1)
    F = ca.Function(
        "loop", [X, dk, xk, nk, ov, om, p], [ca.vertcat(z, s_next, buf_next, way_next), u]
    )
    sim = F.mapaccum("loop_sim", n_samples - 1)

    t = np.arange(n_samples) * Ts
    u_pre = np.asarray(ctrl.u_pre, float)
    x0 = _rest_state(model, params, u_pre)
    X0 = np.concatenate([x0, np.asarray(ctrl.s0, float), np.full(nb, x0[0]), np.tile(u_pre, nio)])
    dgrid = _d_grid(t[:-1], h, substeps, w, x_cart)
    xc = np.zeros(n_samples - 1) if x_cart is None else np.asarray(x_cart(t[:-1]), float)
    pv = np.array(param_values(model, params))
    noise = np.zeros((n_samples, 3)) if meas_noise is None else np.asarray(meas_noise, float)
    ovals, omask = np.zeros((n_samples, 4)), np.zeros((n_samples, 4))
    if meas_override is not None:
        omask = np.asarray(meas_override[1], float)
        ovals = np.where(omask > 0.5, np.asarray(meas_override[0], float), 0.0)
    Xs, us = sim(
        X0,
        dgrid,
        xc[None, :],
        noise[:-1].T,
        ovals[:-1].T,
        omask[:-1].T,
        np.tile(pv[:, None], (1, n_samples - 1)),
    )
    Xs = np.vstack([X0[None, :], np.array(Xs).T])
    us = np.array(us).T
    us = np.vstack([us, us[-1:]])
    traj = Trajectory(t, Xs[:, :nx], tuple(str(q) for q in model.states))
    return LoopResult(
        traj=traj,
        u=us,
        forces=cable_forces(params, traj, model),
        w=np.asarray(w(t), float),
        s=Xs[:, nx : nx + ns],
    )


def _torque_ode(
    model: Model, des: cd.Design, op: cd.OperatingPoint, limits: dict | None
) -> tuple[ca.Function, ca.Function]:
    x, uref, d, p = (
        ca.SX.sym("x", len(model.states)),
        ca.SX.sym("u", 2),
        ca.SX.sym("d", 3),
        ca.SX.sym("p", len(model.params)),
    )
    K = np.zeros((2, len(model.states)))
    K[:, :6] = des.K
    u = uref - ca.mtimes(ca.DM(K), x - ca.DM(np.concatenate([op.x, np.zeros(K.shape[1] - 6)])))
    if limits is not None:
        u1 = ca.fmin(ca.fmax(u[0], limits["i1_floor"]), limits["i_max"])
        u2 = ca.fmax(ca.fmin(u[1], limits["i2_ceiling"]), -limits["i_max"])
        u = ca.vertcat(u1, u2)
    xdot = plant_ode(model)(x, u, d, p)
    return ca.Function("cl_ode", [x, uref, d, p], [xdot]), ca.Function("cl_u", [x, uref], [u])


def _position_ode(
    model: Model, des: cd.Design, op: cd.OperatingPoint, newton: int = 3
) -> tuple[ca.Function, ca.Function, list[int]]:
    """[x_n, xd_n, other non-drive states] with phi, phid given by the kinematic feedback."""
    nx = len(model.states)
    drive = [1, 2, 4, 5]  # phi1, phi2, phid1, phid2 in the state vector
    keep = [i for i in range(nx) if i not in drive]
    xr = ca.SX.sym("x", len(keep))
    uref = ca.SX.sym("u", 2)  # phi_op (the angles held at the operating point)
    d = ca.SX.sym("d", 3)
    p = ca.SX.sym("p", len(model.params))
    K1, K2 = des.K[:, 0], des.K[:, 1]
    pm = des.model
    if not isinstance(pm, PositionModel):
        raise TypeError(f"{des.name}: a position-mode design needs a PositionModel")
    D_phi, D_x = pm.D_phi, pm.D_x
    S = np.eye(2) - np.outer(K2, D_phi)
    Si = np.linalg.inv(S)
    g_x, g_v, g_c = -Si @ K1, -Si @ K2, Si @ K2 * D_x
    xn, xdn = xr[0], xr[1]
    dxn = xn - op.x[0]
    phi = uref + ca.DM(g_x) * dxn + ca.DM(g_v) * xdn + ca.DM(g_c) * d[0]
    f = plant_ode(model)

    def full(a: ca.SX) -> tuple[ca.SX, ca.SX]:
        phid = ca.DM(g_x) * xdn + ca.DM(g_v) * a + ca.DM(g_c) * d[1]
        parts = [None] * nx
        for j, i in enumerate(keep):
            parts[i] = xr[j]
        parts[1], parts[2], parts[4], parts[5] = phi[0], phi[1], phid[0], phid[1]
        xf = ca.vertcat(*parts)
        return f(xf, ca.DM.zeros(2), d, p), phid

    asym = ca.SX.sym("a")
    val = full(asym)[0][3]
    dval = ca.jacobian(val, asym)
    a = ca.SX(0)
    for _ in range(newton):  # Newton on a = xdd_n(phid(a))
        v, dv = ca.substitute([val, dval], [asym], [a])
        a = a - (v - a) / (dv - 1.0)
    xdot, phid = full(a)
    out = ca.vertcat(*[xdot[i] for i in keep])
    ode = ca.Function("pos_ode", [xr, uref, d, p], [out])
    phis = ca.Function("pos_phi", [xr, uref, d, p], [ca.vertcat(phi, phid)])
    return ode, phis, keep


def simulate_state_feedback(
    params: Params,
    des: cd.Design,
    n_samples: int,
    Ts: float,
    w: Signal,
    x_cart: Signal | None = None,
    substeps: int = 4,
    model: Model | None = None,
    op: cd.OperatingPoint | None = None,
    limits: dict[str, float] | None = None,
) -> LoopResult:
    """The ideal continuous state feedback of a design on the nonlinear plant, output every Ts.

    ``limits`` (from `embedded_controller.current_limits`) applies the tension floor and the
    current saturation to the torque-mode currents; None leaves the feedback unlimited.
    """
    model = build_model(params) if model is None else model
    op = cd.operating_point(params) if op is None else op
    t = np.arange(n_samples) * Ts
    h = Ts / substeps
    pv = np.array(param_values(model, params))
    nx = len(model.states)
    if des.mode == "torque":
        ode, ufun = _torque_ode(model, des, op, limits)
        uref = op.u
        x0 = _rest_state(model, params, op.u)
    else:
        ode, ufun, keep = _position_ode(model, des, op)
        uref = op.x[1:3]
        x_full0 = _rest_state(model, params, op.u)
        x0 = x_full0[keep]
    step1 = rk4_step(ode, 1)
    X = ca.SX.sym("X", ode.size1_in(0))
    dk = ca.SX.sym("dk", 3 * substeps)
    p = ca.SX.sym("p", len(model.params))
    z = X
    for j in range(substeps):
        z = step1(z, ca.DM(uref), dk[3 * j : 3 * j + 3], p, h)
    F = ca.Function("cl", [X, dk, p], [z])
    sim = F.mapaccum("cl_sim", n_samples - 1)
    dgrid = _d_grid(t[:-1], h, substeps, w, x_cart)
    Xs = sim(x0, dgrid, np.tile(pv[:, None], (1, n_samples - 1)))
    Xs = np.vstack([x0[None, :], np.array(Xs).T])
    if des.mode == "torque":
        states = Xs
        u = np.array(ufun.map(n_samples)(Xs.T, np.tile(uref[:, None], (1, n_samples)))).T
    else:
        d_at = _d_grid(t, 0.0, 1, w, x_cart)  # disturbances at the sample instants
        pp = ufun.map(n_samples)(
            Xs.T, np.tile(uref[:, None], (1, n_samples)), d_at, np.tile(pv[:, None], (1, n_samples))
        )
        pp = np.array(pp).T
        states = np.zeros((n_samples, nx))
        states[:, keep] = Xs
        states[:, [1, 2, 4, 5]] = pp
        u = np.full((n_samples, 2), np.nan)  # the drives' currents are not modelled here
    traj = Trajectory(t, states, tuple(str(q) for q in model.states))
    return LoopResult(traj=traj, u=u, forces=cable_forces(params, traj, model), w=w(t))


def sine_response(t: np.ndarray, y: np.ndarray, f_hz: float, t_settle: float) -> complex:
    """Complex amplitude Y of y at f_hz, y ~ Re(Y e^{j 2 pi f t}) + offset, on t >= t_settle."""
    sel = t >= t_settle
    tt = t[sel]
    G = np.column_stack(
        [np.cos(2 * np.pi * f_hz * tt), np.sin(2 * np.pi * f_hz * tt), np.ones_like(tt)]
    )
    c = np.linalg.lstsq(G, y[sel], rcond=None)[0]
    return complex(c[0], -c[1])
