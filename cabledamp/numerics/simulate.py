"""Simulation of the nonlinear model value on a sample grid (CasADi RK4, inputs per sample).

Used wherever the nonlinear Eqs. (1)-(6) (with any effects) must be run against time series:
the simulated sweep of Sec. 3, the record simulator, the identification checks of Figs. 6-11
and the discrepancy workflow.  Inputs are taken at the sample instants and held at the mean of
two neighbouring samples over each step, with ``substeps`` RK4 steps per sample.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import sympy as sp

from cabledamp.core.errors import InputError
from cabledamp.core.params import Params, controller_setting
from cabledamp.derivation import symbols as s
from cabledamp.derivation.effects import build_model, param_values, with_effects
from cabledamp.derivation.model import Model, paper_model
from cabledamp.numerics.casadi_functions import plant_ode, quantities, rk4_step
from cabledamp.numerics.signals import delayed


@dataclass(frozen=True)
class Trajectory:
    """States (N x nx) on the grid t, with the model's state names."""

    t: np.ndarray
    states: np.ndarray
    names: tuple[str, ...]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.states[:, self.names.index(name)]


@functools.lru_cache(maxsize=32)
def _step_map(model: Model, n: int, substeps: int) -> ca.Function:
    """n RK4 steps of the model's ODE (CasADi mapaccum), built once per model value."""
    return rk4_step(plant_ode(model), substeps).mapaccum("sim", n)


@functools.lru_cache(maxsize=16)
def _prescribed_step_map(model: Model, free: tuple[int, ...], n: int) -> ca.Function:
    """n RK4 steps of the states ``free`` with every other state an input (held like u, d)."""
    ode = plant_ode(model)
    nx = len(model.states)
    z = ca.SX.sym("z", len(free))
    md = ca.SX.sym("md", nx + len(model.disturbances))  # the other states, then d
    u = ca.SX.sym("u", len(model.inputs))
    p = ca.SX.sym("p", len(model.params))
    x = ca.vertcat(*[z[free.index(i)] if i in free else md[i] for i in range(nx)])
    zdot = ode(x, u, md[nx:], p)[list(free)]
    sub = ca.Function("prescribed_ode", [z, u, md, p], [zdot])
    return rk4_step(sub, 1, "prescribed_step").mapaccum("prescribed", n)


def _solve_rest(
    model: Model, params: Params, u0: np.ndarray, d0: np.ndarray, guess: np.ndarray
) -> np.ndarray:
    ode = plant_ode(model)
    nx = len(model.states)
    z = ca.SX.sym("z", nx)
    res = ode(z, ca.DM(u0), ca.DM(d0), ca.DM(param_values(model, params)))
    # unknowns: positions and lag states; equations: accelerations and lag rates
    unknown = [i for i in range(nx) if model.states[i] not in model.speeds]
    eqs = [res[i] for i in range(nx) if model.states[i] not in model.coords]
    zz = ca.SX.sym("zz", len(unknown))
    x_full = ca.vertcat(*[zz[unknown.index(i)] if i in unknown else 0.0 for i in range(nx)])
    g = ca.Function("g", [zz], [ca.substitute(ca.vertcat(*eqs), z, x_full)])
    solver = ca.rootfinder("eq", "newton", g, {"abstol": 1e-12, "max_iter": 80})
    sol = np.array(solver(guess[unknown])).ravel()
    x0 = np.zeros(nx)
    x0[unknown] = sol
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
    substeps: int = 2,
) -> Trajectory:
    """Run the nonlinear model on the grid t with currents u (N x 2) and disturbances d (N x 3)."""
    model = build_model(params) if model is None else model
    t = np.asarray(t, float)
    n = len(t)
    u = np.asarray(u, float).reshape(n, len(model.inputs))
    d = np.zeros((n, len(model.disturbances))) if d is None else np.asarray(d, float)
    if x0 is None:
        x0 = equilibrium(model, params, u[0], d[0])
    h = float(t[1] - t[0])
    u_mid = 0.5 * (u[:-1] + u[1:])
    d_mid = 0.5 * (d[:-1] + d[1:])
    pv = np.array(param_values(model, params))
    sim = _step_map(model, n - 1, substeps)
    out = sim(x0, u_mid.T, d_mid.T, np.tile(pv[:, None], (1, n - 1)), np.full((1, n - 1), h))
    states = np.vstack([np.asarray(x0, float)[None, :], np.array(out).T])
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
    n = len(t)
    md = np.column_stack([np.asarray(states, float), np.asarray(d, float)])
    u = np.asarray(u, float)
    sim = _prescribed_step_map(model, tuple(free), n - 1)
    pv = np.array(param_values(model, params))
    out = sim(
        md[0, list(free)],
        (0.5 * (u[:-1] + u[1:])).T,
        (0.5 * (md[:-1] + md[1:])).T,
        np.tile(pv[:, None], (1, n - 1)),
        np.full((1, n - 1), float(t[1] - t[0])),
    )
    return np.vstack([md[0, list(free)][None, :], np.array(out).T])


def cable_forces(params: Params, traj: Trajectory, model: Model | None = None) -> np.ndarray:
    """Cable tensions F_1, F_2 (N x 2) along a trajectory (Eq. (2), effects included)."""
    model = build_model(params) if model is None else model
    f = quantities(model, [s.F1, s.F2], "cable_forces")
    n = len(traj.t)
    fm = f.map(n)
    pv = np.array(param_values(model, params))
    zeros_u = np.zeros((len(model.inputs), n))
    zeros_d = np.zeros((len(model.disturbances), n))
    q = fm(traj.states.T, zeros_u, zeros_d, np.tile(pv[:, None], (1, n)))
    return np.array(q).T


def measured_x_n(model: Model, params: Params, traj: Trajectory) -> np.ndarray:
    """The recorded tip position: x_n, delayed where the model has a measurement delay."""
    xn = traj["x_n"]
    delay_sym: sp.Symbol | None = model.output_delays.get("x_n")
    if delay_sym is None:
        return xn
    return delayed(xn, float(params[str(delay_sym)]), 1.0 / float(traj.t[1] - traj.t[0]))
