"""One sample of the embedded loop as a CasADi function: measure, controller step, I/O delay, plant.

The loop of `closed_loop.simulate_embedded`, built once for a model structure and a controller
and kept, so that a fit (`cabledamp.diagnosis.closed_loop_fit`) runs it for many parameter
values: the parameters are an input.  At t_k the controller sees y = [x_n, phi1, phi2, x]
measured -- x_n as recorded (the model's output map of the tip position, delayed by the
measurement delay where the model has one, linearly interpolated between the kept past
samples), plus sensor noise, or replaced by an override -- and takes one step; its command
reaches the drives ``io_delay`` samples later (`with_io_delay`, the controller step the
closed-loop FMU runs too) and is held (ZOH) while the plant takes
``substeps`` RK4 steps of Eqs. (1)-(6) (with the model's effects), the disturbances
[x, xd, w] given at each substep's midpoint.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from cabledamp.control.embedded import EmbeddedController
from cabledamp.core.params import Params
from cabledamp.derivation.effects import param_values
from cabledamp.derivation.model import Model
from cabledamp.numerics.buffered import evaluate
from cabledamp.numerics.casadi_functions import plant_ode, recorded_map, rk4_step
from cabledamp.numerics.compiled import compiled
from cabledamp.numerics.controller_functions import (
    ControllerFunction,
    controller_function,
    with_io_delay,
)
from cabledamp.numerics.simulate import equilibrium

Signal = Callable[[np.ndarray], np.ndarray]

# past x_n samples kept for a measurement delay: delays up to this many samples are modelled
MAX_DELAY_SAMPLES = 25


def disturbance_grid(
    t0: np.ndarray, h: float, n_sub: int, w: Signal, x_cart: Signal | None
) -> np.ndarray:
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


@dataclass(frozen=True)
class LoopRun:
    """States on the sample grid: plant (N x nx), controller (N x ns); currents at the drives."""

    x: np.ndarray
    s: np.ndarray
    u: np.ndarray  # N x 2 (last row repeats the one before), A


@dataclass(frozen=True)
class MeasurementChanges:
    """What the controller sees besides the model's outputs (each n_samples x channels).

    ``noise`` (x 3) is added to the measured [x_n, phi1, phi2], which are then rounded to the
    ``steps`` of the sensors (`Sensors.steps`; 0: continuous); ``values`` (x 4) replace the
    measured y where ``mask`` (x 4) is true (sensor faults, or the recorded cart position)."""

    noise: np.ndarray | None = None
    values: np.ndarray | None = None
    mask: np.ndarray | None = None
    steps: tuple[float, float, float] = (0.0, 0.0, 0.0)


_STEP_CACHE: dict[int, tuple[EmbeddedController, ControllerFunction]] = {}


def _controller_step(ctrl: EmbeddedController, io_delay: int) -> ControllerFunction:
    """The controller's CasADi step behind ``io_delay`` samples of I/O delay
    (`with_io_delay`), the translation kept for a few controllers."""
    hit = _STEP_CACHE.get(id(ctrl))
    if hit is not None and hit[0] is ctrl:
        return with_io_delay(hit[1], io_delay)
    if len(_STEP_CACHE) >= 8:
        _STEP_CACHE.pop(next(iter(_STEP_CACHE)))
    fn = controller_function(ctrl)
    _STEP_CACHE[id(ctrl)] = (ctrl, fn)
    return with_io_delay(fn, io_delay)


def _delayed(model: Model, xp: ca.SX, buf: ca.SX, p: ca.SX, Ts: float) -> ca.SX:
    """The measured tip position: the (delayed) tip position through the output map."""
    if buf.numel() == 0:
        return recorded_map(model, xp[0], p)
    index = list(model.params).index(model.output_delays["x_n"])
    lag = p[index] / Ts
    hist = ca.vertcat(xp[0], buf)
    hats = [ca.fmax(0, 1 - ca.fabs(lag - j)) for j in range(hist.numel())]
    return recorded_map(model, sum(h * hist[j] for j, h in enumerate(hats)), p)


@dataclass(frozen=True)
class EmbeddedLoop:
    """The loop function of a model and a controller, and its run over a whole record."""

    model: Model
    ctrl: EmbeddedController
    substeps: int
    io_delay: int
    n_hist: int  # past x_n samples kept (0 without a measurement delay)
    step: ca.Function
    s0: np.ndarray  # controller states, then the commands on their way (the preload)
    _runs: dict[int, ca.Function] = field(default_factory=dict, compare=False, repr=False)

    @property
    def Ts(self) -> float:
        """The controller's sample time, s."""
        return float(self.ctrl.Ts)

    def run(
        self,
        params: Params,
        n_samples: int,
        w: Signal,
        x_cart: Signal | None = None,
        changes: MeasurementChanges | None = None,
    ) -> LoopRun:
        """The loop from rest (the preload on the drives, s0 in the controller) for n_samples."""
        changes = MeasurementChanges() if changes is None else changes
        ctrl, Ts = self.ctrl, self.Ts
        nx = len(self.model.states)
        t = np.arange(n_samples) * Ts
        x0 = equilibrium(self.model, params, np.asarray(ctrl.u_pre, float))
        X0 = np.concatenate([x0, self.s0, np.full(self.n_hist, x0[0])])
        m = n_samples - 1
        dgrid = disturbance_grid(t[:-1], Ts / self.substeps, self.substeps, w, x_cart)
        xc = np.zeros(m) if x_cart is None else np.asarray(x_cart(t[:-1]), float)
        pv = np.array(param_values(self.model, params))
        noise = np.zeros((n_samples, 3)) if changes.noise is None else changes.noise
        omask = np.zeros((n_samples, 4)) if changes.mask is None else changes.mask
        omask = np.asarray(omask, float)
        ovals = np.zeros((n_samples, 4)) if changes.values is None else changes.values
        ovals = np.where(omask > 0.5, np.asarray(ovals, float), 0.0)
        if m not in self._runs:
            self._runs[m] = self.step.mapaccum("loop_sim", m)
        sim = self._runs[m]
        Xs, us = evaluate(
            sim,
            X0,
            dgrid,
            xc[None, :],
            np.asarray(noise, float)[:-1].T,
            ovals[:-1].T,
            omask[:-1].T,
            np.asarray(changes.steps, float)[:, None],
            pv[:, None],
        )
        Xs = np.vstack([X0[None, :], Xs.T])
        us = us.T
        ns = len(ctrl.s)
        return LoopRun(x=Xs[:, :nx], s=Xs[:, nx : nx + ns], u=np.vstack([us, us[-1:]]))


def embedded_loop(
    model: Model,
    ctrl: EmbeddedController,
    params: Params,
    substeps: int = 4,
    io_delay: int | None = None,
    compile_c: bool = False,
) -> EmbeddedLoop:
    """Build the loop function (``compile_c``: as machine code, `numerics.compiled`).

    The measurement delay's history is sized for ``params``' delay and at least
    `MAX_DELAY_SAMPLES`, so the same function serves a fit of the delay."""
    nio = ctrl.n_delay if io_delay is None else int(io_delay)
    Ts = float(ctrl.Ts)
    nb = 0
    if "x_n" in model.output_delays:
        lag = float(params[str(model.output_delays["x_n"])]) / Ts
        nb = max(MAX_DELAY_SAMPLES, math.floor(lag) + 1)
    nx = len(model.states)
    delayed = _controller_step(ctrl, nio)
    nz = len(delayed.s0)  # controller states and the commands on their way
    step1 = rk4_step(plant_ode(model), 1)
    X = ca.SX.sym("X", nx + nz + nb)
    dk = ca.SX.sym("dk", 3 * substeps)
    xk = ca.SX.sym("xk")
    nk = ca.SX.sym("nk", 3)
    ov = ca.SX.sym("ov", 4)  # measurement overrides
    om = ca.SX.sym("om", 4)  # 1 where the override applies
    qk = ca.SX.sym("qk", 3)  # quantization steps of [x_n, phi1, phi2] (0: continuous)
    p = ca.SX.sym("p", len(model.params))
    xp, z_ctrl, buf = X[:nx], X[nx : nx + nz], X[nx + nz :]
    xn_meas = _delayed(model, xp, buf, p, Ts)
    noisy = [xn_meas + nk[0], xp[1] + nk[1], xp[2] + nk[2]]
    read = [
        ca.if_else(qk[j] > 0, ca.floor(noisy[j] / qk[j] + 0.5) * qk[j], noisy[j]) for j in range(3)
    ]
    y_true = ca.vertcat(*read, xk)
    y = ca.vertcat(*[ca.if_else(om[i] > 0.5, ov[i], y_true[i]) for i in range(4)])
    u, z_next = delayed.step(y, z_ctrl)
    h = Ts / substeps
    z = xp
    for j in range(substeps):
        z = step1(z, u, dk[3 * j : 3 * j + 3], p, h)
    buf_next = ca.vertcat(xp[0], buf[: nb - 1]) if nb else ca.SX(0, 1)
    fn = ca.Function(
        "cabledamp_loop", [X, dk, xk, nk, ov, om, qk, p], [ca.vertcat(z, z_next, buf_next), u]
    )
    step = compiled(fn) if compile_c else fn
    return EmbeddedLoop(model, ctrl, substeps, nio, nb, step, np.asarray(delayed.s0, float))
