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

from dataclasses import dataclass

import casadi as ca
import numpy as np

from cabledamp.control import design as cd
from cabledamp.control.embedded import EmbeddedController
from cabledamp.control.embedded_loop import (
    MeasurementChanges,
    Signal,
    disturbance_grid,
    embedded_loop,
)
from cabledamp.control.models import PositionModel
from cabledamp.core.params import Params
from cabledamp.derivation.effects import build_model, param_values
from cabledamp.derivation.model import Model
from cabledamp.numerics.buffered import evaluate
from cabledamp.numerics.casadi_functions import plant_ode, rk4_step
from cabledamp.numerics.simulate import Trajectory, cable_forces, equilibrium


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


def _rest_state(model: Model, params: Params, u0: np.ndarray) -> np.ndarray:
    return equilibrium(model, params, u0)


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
    meas_steps: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> LoopResult:
    """The discrete controller at T_s on the nonlinear plant for n_samples samples.

    The controller sees x_n as recorded (the model's output map of the tip position, delayed
    where the model has a measurement delay).  ``meas_noise`` (n_samples x 3) is added to the
    measured [x_n, phi1, phi2] it sees (sensor noise); the returned states are the true ones.
    ``meas_override`` = (values, mask), both n_samples x 4, replaces the measured y where mask
    is true (sensor faults: NaN, +-inf, jumps, a frozen encoder).  ``meas_steps``: the
    quantization steps of [x_n, phi1, phi2] the noisy readings are rounded to
    (`Sensors.steps`; 0: continuous).  ``io_delay``: samples from
    the controller's output to the drives (default the controller's ``n_delay``).
    ``LoopResult.u`` holds the currents the drives receive.
    """
    model = build_model(params) if model is None else model
    loop = embedded_loop(model, ctrl, params, substeps, io_delay)
    values, mask = (None, None) if meas_override is None else meas_override
    run = loop.run(
        params, n_samples, w, x_cart, MeasurementChanges(meas_noise, values, mask, meas_steps)
    )
    t = np.arange(n_samples) * loop.Ts
    traj = Trajectory(t, run.x, tuple(str(q) for q in model.states))
    return LoopResult(
        traj=traj,
        u=run.u,
        forces=cable_forces(params, traj, model),
        w=np.asarray(w(t), float),
        s=run.s,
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
    dgrid = disturbance_grid(t[:-1], h, substeps, w, x_cart)
    (Xs,) = evaluate(sim, x0, dgrid, pv)
    Xs = np.vstack([x0[None, :], Xs.T])
    if des.mode == "torque":
        states = Xs
        u = evaluate(ufun.map(n_samples), Xs.T, uref)[0].T
    else:
        d_at = disturbance_grid(t, 0.0, 1, w, x_cart)  # disturbances at the sample instants
        pp = evaluate(ufun.map(n_samples), Xs.T, uref, d_at, pv)[0].T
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
