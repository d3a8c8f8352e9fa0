"""Simulation of the nonlinear model value on a sample grid (CasADi RK4, inputs per sample).

Used wherever the nonlinear Eqs. (1)-(6) (with any effects) must be run against time series:
the simulated sweep of Sec. 3, the record simulator, the identification checks of Figs. 6-11
and the discrepancy workflow.  Inputs are taken at the sample instants and held at the mean of
two neighbouring samples over each step (`staged`), with ``substeps`` RK4 steps per sample.
The steps run as a CasADi ``mapaccum`` of `CHUNK` steps called in a loop (a mapaccum as long
as a record is slow to build); `simulate_sensitivities` steps the forward sensitivities of the
discrete map along with the states, for the output-error fits of the discrepancy workflow.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import sympy as sp

from cabledamp.core.errors import InputError
from cabledamp.core.params import RK4_SUBSTEPS, Params, controller_setting
from cabledamp.derivation import symbols as s
from cabledamp.derivation.effects import build_model, param_values, with_effects
from cabledamp.derivation.model import Model, paper_model
from cabledamp.numerics.buffered import evaluate
from cabledamp.numerics.casadi_functions import (
    model_symbols,
    plant_ode,
    quantities,
    recorded_map,
    rk4,
    rk4_step,
)
from cabledamp.numerics.compiled import compiled
from cabledamp.numerics.signals import delayed

CHUNK = 1000  # steps per CasADi call

Groups = tuple[tuple[str, ...], ...]  # parameters to differentiate by: tied keys per group


@dataclass(frozen=True)
class Trajectory:
    """States (N x nx) on the grid t, with the model's state names."""

    t: np.ndarray
    states: np.ndarray
    names: tuple[str, ...]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.states[:, self.names.index(name)]


def staged(samples: np.ndarray, hold: bool = False) -> np.ndarray:
    """Inputs over each step, (N - 1) x k: the mean of the two neighbouring samples, or with
    ``hold`` the step's first sample (a zero-order hold: FMI's input hold, a sampled drive)."""
    v = np.asarray(samples, float)
    return v[:-1] if hold else 0.5 * (v[:-1] + v[1:])


@functools.lru_cache(maxsize=32)
def _ode(model: Model) -> ca.Function:
    return plant_ode(model)


@functools.lru_cache(maxsize=32)
def sensitivity_step(model: Model, groups: Groups = (), substeps: int = 1) -> ca.Function:
    """One RK4 step over h of the states and their sensitivities: (z, u, d, p, h) -> z_next.

    z stacks x and S = dx/dtheta column by column (one column per group; a group ties its
    keys to one value).  RK4 is applied to x together with the variational equations
    S' = f_x S + f_p T (T: which parameters each group moves), so S_next is exactly the
    Jacobian of the RK4 map x -> x_next, and the fastest form measured (the paper's model, 10
    groups, 40000 steps: 3373 SX instructions per step and 0.34 s, against 5514 and 1.0 s for
    ``ca.jacobian`` of the step, 7576 and 0.78 s for ``ca.jtimes``).  Without groups it is
    `rk4_step` of the model's right-hand side.
    """
    ode = _ode(model)
    if not groups:
        return rk4_step(ode, substeps, "sensitivity_step")
    names = [str(q) for q in model.params]
    tie = np.zeros((len(names), len(groups)))
    for j, keys in enumerate(groups):
        for k in keys:
            tie[names.index(k), j] = 1.0
    x, u, d, p = model_symbols(model)
    nx, ng = len(model.states), len(groups)
    f = ode(x, u, d, p)
    f_x, f_p = ca.jacobian(f, x), ca.jacobian(f, p) @ ca.DM(tie)

    def rate(z: ca.SX) -> ca.SX:
        fz, ax, bx = ca.substitute([f, f_x, f_p], [x], [z[:nx]])
        return ca.vertcat(fz, ca.vec(ax @ ca.reshape(z[nx:], nx, ng) + bx))

    z = ca.SX.sym("z", nx * (1 + ng))
    h = ca.SX.sym("h")
    z_next = rk4(rate, z, h, substeps)
    return ca.Function(
        "sensitivity_step", [z, u, d, p, h], [z_next], ["z", "u", "d", "p", "h"], ["z_next"]
    )


def _chunk(step: ca.Function, rows: tuple[int, ...]) -> ca.Function:
    """`CHUNK` steps: (z0, u, d, p, h) -> (z after the last, rows of z after each step)."""
    acc = step.mapaccum("steps", CHUNK)
    z0 = ca.MX.sym("z0", step.size1_in(0))
    u = ca.MX.sym("u", step.size1_in(1), CHUNK)
    d = ca.MX.sym("d", step.size1_in(2), CHUNK)
    p = ca.MX.sym("p", step.size1_in(3))
    h = ca.MX.sym("h")
    traj = acc(z0, u, d, p, h)
    return ca.Function("chunk", [z0, u, d, p, h], [traj[:, CHUNK - 1], traj[list(rows), :]])


@functools.lru_cache(maxsize=32)
def _sensitivity_chunk(
    model: Model, groups: Groups, substeps: int, rows: tuple[int, ...], native: bool = False
) -> ca.Function:
    chunk = _chunk(sensitivity_step(model, groups, substeps), rows)
    return compiled(chunk) if native else chunk


def _run(
    chunk: ca.Function,
    z0: np.ndarray,
    rows: tuple[int, ...],
    u: np.ndarray,
    d: np.ndarray,
    pv: np.ndarray,
    h: float,
    step: ca.Function | None = None,
) -> np.ndarray:
    """The rows of z at the start and after each step ((steps + 1) x rows); u, d are staged
    (one row per step).  The steps after the last full chunk are taken one at a time with
    ``step`` (the chunk's own step: the same arithmetic), else in a chunk padded with the
    last inputs; so with ``step`` a short run costs its own steps, not `CHUNK` of them.  The
    chunks are evaluated on numpy memory (CasADi's ``Function.buffer``): a row-major block of
    steps is the column-major matrix the chunk takes and gives, so nothing is converted."""
    steps = len(u)
    tail = steps % CHUNK if step is not None else 0
    pad = 0 if step is not None else (-steps) % CHUNK
    if pad:
        u = np.vstack([u, np.repeat(u[-1:], pad, axis=0)])
        d = np.vstack([d, np.repeat(d[-1:], pad, axis=0)])
    u, d = np.ascontiguousarray(u, float), np.ascontiguousarray(d, float)
    out = np.empty((steps + pad + 1, len(rows)))
    z = np.array(z0, float)
    out[0] = z[list(rows)]
    z_next = np.empty_like(z)
    pv, hv = np.ascontiguousarray(pv, float), np.array([h], float)
    buffer, evaluate = chunk.buffer()
    buffer.set_arg(0, memoryview(z))
    buffer.set_arg(3, memoryview(pv))
    buffer.set_arg(4, memoryview(hv))
    buffer.set_res(0, memoryview(z_next))
    for c in range(0, steps + pad - tail, CHUNK):
        buffer.set_arg(1, memoryview(u[c : c + CHUNK]))
        buffer.set_arg(2, memoryview(d[c : c + CHUNK]))
        buffer.set_res(1, memoryview(out[1 + c : 1 + c + CHUNK]))
        evaluate()
        z[:] = z_next
    for k in range(steps - tail, steps):
        z = np.asarray(step(z, u[k], d[k], pv, h), float).ravel()
        out[k + 1] = z[list(rows)]
    return out[: steps + 1]


def simulate_sensitivities(
    model: Model,
    params: Params,
    x0: np.ndarray,
    u: np.ndarray,
    d: np.ndarray,
    h: float,
    groups: Groups = (),
    rows: tuple[int, ...] | None = None,
    sens_rows: tuple[int, ...] = (),
    substeps: int = 1,
    native: bool = False,
    hold: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """States and their sensitivities to the grouped parameters on a sample grid.

    ``u``, ``d`` are the samples (N x 2, N x 3), staged like `simulate`; the sensitivities
    start at zero (x0 does not depend on the parameters).  Returns the states ``rows``
    (N x len(rows), all by default) and dx[sens_rows]/dtheta (N x len(sens_rows) x groups).
    With ``native`` the steps run as compiled C (`cabledamp.numerics.compiled`), equal to
    rounding; with ``hold`` each step's inputs are its first samples (`staged`).
    """
    nx = len(model.states)
    rows = tuple(range(nx)) if rows is None else tuple(rows)
    sens_rows = tuple(sens_rows) if groups else ()
    picked = rows + tuple(nx + j * nx + i for j in range(len(groups)) for i in sens_rows)
    z0 = np.concatenate([np.asarray(x0, float), np.zeros(nx * len(groups))])
    chunk = _sensitivity_chunk(model, tuple(groups), substeps, picked, native)
    step = None if native else sensitivity_step(model, tuple(groups), substeps)
    pv = np.array(param_values(model, params))
    z = _run(chunk, z0, picked, staged(u, hold), staged(d, hold), pv, h, step)
    n = len(z)
    sens = z[:, len(rows) :].reshape(n, len(groups), len(sens_rows)).transpose(0, 2, 1)
    return z[:, : len(rows)], sens


@functools.lru_cache(maxsize=16)
def _prescribed_chunk(model: Model, free: tuple[int, ...]) -> ca.Function:
    """`CHUNK` RK4 steps of the states ``free`` with every other state an input (held like u, d)."""
    ode = _ode(model)
    nx = len(model.states)
    z = ca.SX.sym("z", len(free))
    md = ca.SX.sym("md", nx + len(model.disturbances))  # the other states, then d
    u = ca.SX.sym("u", len(model.inputs))
    p = ca.SX.sym("p", len(model.params))
    x = ca.vertcat(*[z[free.index(i)] if i in free else md[i] for i in range(nx)])
    zdot = ode(x, u, md[nx:], p)[list(free)]
    sub = ca.Function("prescribed_ode", [z, u, md, p], [zdot])
    return _chunk(rk4_step(sub, 1, "prescribed_step"), tuple(range(len(free))))


@functools.lru_cache(maxsize=32)
def _rest_solver(model: Model) -> tuple[ca.Function, tuple[int, ...]]:
    """Newton on f = 0 for a model's rest state: (guess, [u0; d0; p]) -> the unknowns, which
    are the positions and lag states (the accelerations and lag rates are the equations)."""
    ode = _ode(model)
    nx = len(model.states)
    unknown = tuple(i for i in range(nx) if model.states[i] not in model.speeds)
    zz = ca.SX.sym("zz", len(unknown))
    u = ca.SX.sym("u", len(model.inputs))
    d = ca.SX.sym("d", len(model.disturbances))
    p = ca.SX.sym("p", len(model.params))
    x_full = ca.vertcat(*[zz[unknown.index(i)] if i in unknown else 0.0 for i in range(nx)])
    res = ode(x_full, u, d, p)
    eqs = ca.vertcat(*[res[i] for i in range(nx) if model.states[i] not in model.coords])
    g = ca.Function("g", [zz, ca.vertcat(u, d, p)], [eqs])
    return ca.rootfinder("eq", "newton", g, {"abstol": 1e-12, "max_iter": 80}), unknown


def _solve_rest(
    model: Model, params: Params, u0: np.ndarray, d0: np.ndarray, guess: np.ndarray
) -> np.ndarray:
    solver, unknown = _rest_solver(model)
    given = np.concatenate([u0, d0, np.asarray(param_values(model, params), float)])
    sol = np.array(solver(guess[list(unknown)], given)).ravel()
    x0 = np.zeros(len(model.states))
    x0[list(unknown)] = sol
    return x0


def preload_currents(params: Params, force: float | None = None) -> np.ndarray:
    """Currents (i1, i2) that tension both cables with ``force`` newtons at rest.

    The rotor balance of Eq. (1) at rest, k_ti |i_i| = F r_i, with i1 positive and i2 negative
    (the sign convention of Eqs. (1) and (3)); ``force`` defaults to ``F_pre``, 0 gives the
    unloaded stand.
    """
    F = controller_setting(params, "F_pre") if force is None else float(force)
    if not math.isfinite(F) or F < 0.0:
        raise InputError("<parameters>", "F_pre", f"must be a tension >= 0 in N, got {F:g}")
    return np.array([F * params["r_1"] / params["k_t1"], -F * params["r_2"] / params["k_t2"]])


def equilibrium(
    model: Model, params: Params, u0: np.ndarray, d0: np.ndarray | None = None
) -> np.ndarray:
    """Rest state for constant inputs: velocities zero, positions (and lag states) solving f = 0.

    Solved on the model without the non-smooth cable_slack effect: where both cables are taut
    at rest (the preloaded stand), that is the rest state of the slack model too.
    """
    d0 = np.zeros(len(model.disturbances)) if d0 is None else np.asarray(d0, float)
    smooth = with_effects(paper_model(), [e for e in model.effects if e != "cable_slack"])
    return _solve_rest(smooth, params, np.asarray(u0, float), d0, np.zeros(len(smooth.states)))


def simulate(
    params: Params,
    t: np.ndarray,
    u: np.ndarray,
    d: np.ndarray | None = None,
    x0: np.ndarray | None = None,
    model: Model | None = None,
    substeps: int = RK4_SUBSTEPS,
    hold: bool = False,
) -> Trajectory:
    """Run the nonlinear model on the grid t with currents u (N x 2) and disturbances d (N x 3);
    ``hold``: each sample held over the step it starts (`staged`)."""
    model = build_model(params) if model is None else model
    t = np.asarray(t, float)
    n = len(t)
    u = np.asarray(u, float).reshape(n, len(model.inputs))
    d = np.zeros((n, len(model.disturbances))) if d is None else np.asarray(d, float)
    if x0 is None:
        x0 = equilibrium(model, params, u[0], d[0])
    states, _ = simulate_sensitivities(
        model, params, x0, u, d, float(t[1] - t[0]), substeps=substeps, hold=hold
    )
    return Trajectory(t, states, tuple(str(z) for z in model.states))


def simulate_prescribed(
    params: Params,
    t: np.ndarray,
    free: tuple[int, ...],
    states: np.ndarray,
    u: np.ndarray,
    d: np.ndarray,
    model: Model | None = None,
) -> np.ndarray:
    """Integrate the states ``free`` of Eqs. (1)-(6) with the others prescribed (e.g. measured).

    A balance of Eq. (1) as a sub-model (Figs. 6-7, 9-10 of the paper): ``states`` (N x nx) gives
    the prescribed states and, in the columns ``free``, the start; inputs are staged as in
    `simulate`.  Returns the free states (N x len(free)).
    """
    model = build_model(params) if model is None else model
    t = np.asarray(t, float)
    md = np.column_stack([np.asarray(states, float), np.asarray(d, float)])
    u = np.asarray(u, float)
    free = tuple(free)
    chunk = _prescribed_chunk(model, free)
    pv = np.array(param_values(model, params))
    h = float(t[1] - t[0])
    rows = tuple(range(len(free)))
    return _run(chunk, md[0, list(free)], rows, staged(u), staged(md), pv, h)


def cable_forces(params: Params, traj: Trajectory, model: Model | None = None) -> np.ndarray:
    """Cable tensions F_1, F_2 (N x 2) along a trajectory (Eq. (2), effects included)."""
    model = build_model(params) if model is None else model
    f = quantities(model, [s.F1, s.F2], "cable_forces")
    n = len(traj.t)
    fm = f.map(n)
    pv = np.array(param_values(model, params))
    zeros_u = np.zeros((len(model.inputs), n))
    zeros_d = np.zeros((len(model.disturbances), n))
    return evaluate(fm, traj.states.T, zeros_u, zeros_d, pv)[0].T


@functools.lru_cache(maxsize=32)
def _recorded_function(model: Model) -> ca.Function:
    """(x_n, p) -> (recorded x_n, its derivatives by x_n and by p)."""
    xn = ca.SX.sym("x_n")
    p = ca.SX.sym("p", len(model.params))
    g = recorded_map(model, xn, p)
    jac = [ca.densify(ca.jacobian(g, v)) for v in (xn, p)]
    return ca.Function("recorded_x_n", [xn, p], [g, *jac])


def has_output_map(model: Model) -> bool:
    """Does the recorded x_n differ from the state x_n (a measurement term in the model)?"""
    return model.recorded_x_n != s.x_n


def recorded_x_n(
    model: Model, params: Params, x_n: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The output map on a series of tip positions: the recorded x_n (N), its derivative by
    x_n (N) and by the model's parameters (N x len(model.params))."""
    x_n = np.asarray(x_n, float)
    n = len(x_n)
    if not has_output_map(model):
        return x_n.copy(), np.ones(n), np.zeros((n, len(model.params)))
    fn = _recorded_function(model).map(n)
    pv = np.array(param_values(model, params))
    g, dx, dp = evaluate(fn, x_n[None, :], pv)
    return g.ravel(), dx.ravel(), dp.reshape(n, len(pv))


def measured_x_n(model: Model, params: Params, traj: Trajectory) -> np.ndarray:
    """The recorded tip position: the output map (`Model.recorded_x_n`) of x_n, delayed where
    the model has a measurement delay."""
    xn = traj["x_n"]
    delay_sym: sp.Symbol | None = model.output_delays.get("x_n")
    if delay_sym is not None:
        xn = delayed(xn, float(params[str(delay_sym)]), 1.0 / float(traj.t[1] - traj.t[0]))
    return recorded_x_n(model, params, xn)[0]
