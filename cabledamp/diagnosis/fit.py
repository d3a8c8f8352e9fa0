"""Fitting for the discrepancy workflow: equation-error start, output-error refinement.

Two stages, both on the *training* samples of a record only:

1. `equation_error_fit`: the paper's linear least squares (Eqs. (14)-(23)) on all three
   equations of Eq. (1) at once, with every column filtered by one zero-phase low-pass and the
   derivatives taken in the frequency domain under that same filter (so the acceleration is
   never filtered twice, see `filtered_derivatives`).  Effects whose parameters enter
   linearly add columns here (dry friction: -sign(phid_i); a short current lag: -di_i/dt).
   It gives the starting values and the per-equation residuals of step 2.
2. `output_error_fit`: Levenberg-Marquardt on the simulated record.  The candidate's model
   value (`cabledamp.derivation.effects`) is translated to CasADi and stepped with RK4 together
   with its forward sensitivities dx/dtheta (exact derivatives of the discrete map, from CasADi),
   from the measured currents, cart position and tip force only.  Regressors therefore never
   carry the target's sensor noise.  The measured outputs x_n, phi1, phi2 are compared after
   the same drift removal applied to measurement and simulation alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from cabledamp.core.params import Params
from cabledamp.derivation import symbols as s
from cabledamp.derivation.effects import param_values, with_effects
from cabledamp.derivation.model import Model, paper_model
from cabledamp.numerics import signals
from cabledamp.numerics.casadi_functions import plant_ode, quantities, rk4_step
from cabledamp.numerics.signals import DRIFT_CUTOFF, delayed

# parameters identified from the record (geometry and beam are known from the parameter file)
NOMINAL_FREE: tuple[str, ...] = ("k_L", "b_L", "I_1", "I_2", "b_M1", "b_M2", "k_t1", "k_t2")
DRIFT_CUTOFF_HZ = DRIFT_CUTOFF  # the paper subtracts drift below 0.3 Hz (Sec. 2.1.2)
BURN_IN_S = 0.5  # samples after the start of the simulation that are never scored

# lower bounds and typical scales of the fitted parameters
LOWER: dict[str, float] = {
    "b_L": 0.0,
    "b_M1": 0.0,
    "b_M2": 0.0,
    "tau_c1": 0.0,
    "tau_c2": 0.0,
    "T_a1": 2e-5,
    "T_a2": 2e-5,
    "tau_d": 0.0,
    "m_2": 1e-3,
}
UPPER: dict[str, float] = {"tau_d": 0.05}
MODAL_KEYS = ("m_2", "f_2", "zeta_2")  # the second mode as fitted: mass, frequency, damping


def modal_to_physical(params: Params) -> Params:
    """k_2 = m_2 (2 pi f_2)^2, b_2 = 2 zeta_2 m_2 (2 pi f_2) where f_2, zeta_2 are given."""
    out = dict(params)
    if "f_2" in out:
        w = 2 * np.pi * out["f_2"]
        out["k_2"] = out["m_2"] * w**2
        out["b_2"] = 2 * out["zeta_2"] * out["m_2"] * w
    return out


def bounds(key: str, start: Params, fs: float) -> tuple[float, float]:
    """Range a fitted parameter may take.

    A current-loop time constant is kept above 0.6 sample periods: the lag state is stepped
    by RK4 with the sample period, stable for h/T_a < 2.78, and a shorter lag is invisible at
    this sampling rate anyway.  A second bending mode lies above 1.5 times the first (the
    beam alone, sqrt(k/m)) and below 0.4 fs.
    """
    if key in ("T_a1", "T_a2"):
        return 0.6 / fs, 0.05
    if key == "f_2":
        f_beam = np.sqrt(start["k"] / start["m"]) / (2 * np.pi)
        return 1.5 * f_beam, 0.4 * fs
    if key == "zeta_2":
        return 2e-3, 0.7
    if key.startswith("term_"):
        return -np.inf, np.inf
    return LOWER.get(key, 1e-3 * abs(start[key])), UPPER.get(key, np.inf)


def filtered_derivatives(
    y: np.ndarray, fs: float, cutoff: float, order: int = 4, nder: int = 2
) -> list[np.ndarray]:
    """[H y, H y', H y'', ...]: one zero-phase low-pass H, derivatives exact under it.

    The signal is extended evenly (no jump at the period boundary), transformed once, and
    multiplied by H(f) (jw)^k; H(f) = 1 / (1 + (f/cutoff)^(2 order)) is the magnitude of a
    forward-backward Butterworth filter.  Repeated differentiation of an already filtered
    signal would filter the acceleration twice and lose it near the cutoff.
    """
    y = np.asarray(y, float)
    n = len(y)
    ext = np.concatenate([y, y[::-1]])
    spec = np.fft.rfft(ext)
    f = np.fft.rfftfreq(2 * n, 1.0 / fs)
    h = 1.0 / (1.0 + (f / cutoff) ** (2 * order))
    jw = 2j * np.pi * f
    return [np.fft.irfft(spec * h * jw**k, 2 * n)[:n] for k in range(nder + 1)]


DRIFT_ORDER = 2  # the workflow's drift filter (its thresholds are calibrated with it)


def remove_drift(y: np.ndarray, fs: float) -> np.ndarray:
    """The record's drift (below 0.3 Hz) removed, zero phase, along axis 0 (2nd order)."""
    return signals.remove_drift(y, fs, DRIFT_CUTOFF_HZ, DRIFT_ORDER)


@dataclass
class Data:
    """A record prepared for fitting: inputs, drift-free outputs, split and initial state."""

    t: np.ndarray
    fs: float
    u: np.ndarray  # N x 2 measured currents
    d: np.ndarray  # N x 3 cart position, cart velocity, tip force
    y: np.ndarray  # N x 3 measured x_n, phi1, phi2, drift removed
    raw: dict[str, np.ndarray]
    train: np.ndarray  # bool mask
    test: np.ndarray  # bool mask
    blocks: list[tuple[int, int, str]]
    pos0: np.ndarray  # x_n, phi1, phi2 at the start (smoothed)
    vel0: np.ndarray  # their rates at the start
    excited: tuple[bool, bool]  # is drive i's current varied?
    filt: dict[str, list[np.ndarray]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t)


def split_blocks(n: int, fs: float, n_blocks: int = 8) -> list[tuple[int, int, str]]:
    """Contiguous blocks after the burn-in, alternately training and held out."""
    start = int(round(BURN_IN_S * fs))
    edges = np.linspace(start, n, n_blocks + 1).astype(int)
    return [
        (int(edges[j]), int(edges[j + 1]), "train" if j % 2 == 0 else "test")
        for j in range(n_blocks)
    ]


def prepare(columns: dict[str, np.ndarray], n_blocks: int = 8, cutoff: float = 60.0) -> Data:
    """Prepare a record (the record format's columns) for the fits of the workflow."""
    t = np.asarray(columns["t"], float)
    fs = 1.0 / float(t[1] - t[0])
    n = len(t)
    cutoff = min(cutoff, 0.3 * fs)
    filt = {
        name: filtered_derivatives(columns[name], fs, cutoff)
        for name in ("x_n", "phi1", "phi2", "x")
    }
    u = np.column_stack([columns["i1"], columns["i2"]])
    w = np.asarray(columns.get("w", np.zeros(n)), float)
    d = np.column_stack([columns["x"], filt["x"][1], w])
    y = np.column_stack([columns["x_n"], columns["phi1"], columns["phi2"]])
    y = remove_drift(y, fs)
    blocks = split_blocks(n, fs, n_blocks)
    train = np.zeros(n, bool)
    test = np.zeros(n, bool)
    for a, b, kind in blocks:
        (train if kind == "train" else test)[a:b] = True
    pos0 = np.array([filt[c][0][0] for c in ("x_n", "phi1", "phi2")])
    vel0 = np.array([filt[c][1][0] for c in ("x_n", "phi1", "phi2")])
    spread = [float(np.std(u[:, j] - np.mean(u[:, j]))) for j in range(2)]
    top = max(spread) if max(spread) > 0 else 1.0
    excited = (spread[0] > 0.1 * top, spread[1] > 0.1 * top)
    raw = {k: np.asarray(v, float) for k, v in columns.items()}
    return Data(t, fs, u, d, y, raw, train, test, blocks, pos0, vel0, excited, filt)


# --------------------------------------------------------------------------------------
# candidate models
# --------------------------------------------------------------------------------------

_MODEL_CACHE: dict[tuple[str, ...], Model] = {}


def candidate_model(effects: tuple[str, ...]) -> Model:
    """The paper's model with the named effects (measurement delay is an output map only)."""
    key = tuple(sorted(effects))
    if key not in _MODEL_CACHE:
        _MODEL_CACHE[key] = with_effects(paper_model(), list(key))
    return _MODEL_CACHE[key]


def initial_state(model: Model, params: Params, data: Data) -> np.ndarray:
    """Measured positions and rates at the start; added states at their quasi-static values."""
    x0 = np.zeros(len(model.states))
    names = [str(z) for z in model.states]
    for j, (q, v) in enumerate((("x_n", "xd_n"), ("phi1", "phid1"), ("phi2", "phid2"))):
        x0[names.index(q)] = data.pos0[j]
        x0[names.index(v)] = data.vel0[j]
    if "M_1lag" in names:
        x0[names.index("M_1lag")] = params["k_t1"] * data.u[0, 0]
        x0[names.index("M_2lag")] = params["k_t2"] * data.u[0, 1]
    if "q_2" in names:
        x0[names.index("q_2")] = data.pos0[0]
        x0[names.index("qd_2")] = data.vel0[0]
    return x0


_SENS_CACHE: dict[tuple, tuple[ca.Function, list[int]]] = {}
_ODE_CACHE: dict[tuple[str, ...], ca.Function] = {}


def _ode(model: Model) -> ca.Function:
    if model.effects not in _ODE_CACHE:
        _ODE_CACHE[model.effects] = plant_ode(model)
    return _ODE_CACHE[model.effects]


def _sim_function(
    model: Model, groups: tuple[tuple[str, ...], ...]
) -> tuple[ca.Function, list[int]]:
    """RK4 steps of the model with forward sensitivities to the grouped parameters."""
    key = (model.effects, groups)
    if key in _SENS_CACHE:
        return _SENS_CACHE[key]
    ode = _ode(model)
    nx, npar = len(model.states), len(model.params)
    names = [str(p) for p in model.params]
    ng = len(groups)
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", len(model.inputs))
    d = ca.SX.sym("d", len(model.disturbances))
    p = ca.SX.sym("p", npar)
    h = ca.SX.sym("h")
    if ng:
        # variational equations S' = (df/dx) S + (df/dp) T, stepped by the same RK4
        tie = np.zeros((npar, ng))
        for g, keys in enumerate(groups):
            for k in keys:
                tie[names.index(k), g] = 1.0
        xs = ca.SX.sym("xs", nx)
        f = ode(xs, u, d, p)
        fa = ca.jacobian(f, xs)
        fb = ca.jacobian(f, p) @ ca.DM(tie)
        z = ca.SX.sym("z", nx * (1 + ng))

        def rhs(zz: ca.SX) -> ca.SX:
            xx = zz[:nx]
            ss = ca.reshape(zz[nx:], nx, ng)
            ax, bx, fx = ca.substitute([fa, fb, f], [xs], [xx])
            return ca.vertcat(fx, ca.vec(ax @ ss + bx))

        k1 = rhs(z)
        k2 = rhs(z + h / 2 * k1)
        k3 = rhs(z + h / 2 * k2)
        k4 = rhs(z + h * k3)
        zn = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    else:
        z = x
        zn = rk4_step(ode, 1)(x, u, d, p, h)
    acc = ca.Function("sens_step", [z, u, d, p, h], [zn]).mapaccum("sens_acc", CHUNK)
    # only the rows the fit reads leave CasADi: the six base states, and the sensitivities
    # of x_n, phi1, phi2; the last column carries the state on to the next chunk
    rows = list(range(6)) + [nx + j * nx + i for j in range(ng) for i in range(3)]
    z0 = ca.MX.sym("z0", z.numel())
    um = ca.MX.sym("u", u.numel(), CHUNK)
    dm = ca.MX.sym("d", d.numel(), CHUNK)
    pm = ca.MX.sym("p", npar)
    hm = ca.MX.sym("h")
    traj = acc(z0, um, dm, pm, hm)
    fn = ca.Function("sens_sim", [z0, um, dm, pm, hm], [traj[:, CHUNK - 1], traj[rows, :]])
    if len(_SENS_CACHE) > 24:
        _SENS_CACHE.clear()
    _SENS_CACHE[key] = (fn, rows)
    return fn, rows


CHUNK = 1000  # steps per CasADi call (a long mapaccum is slow to construct)


def _run_chunks(
    fn: ca.Function,
    rows: list[int],
    z0: np.ndarray,
    u: np.ndarray,
    d: np.ndarray,
    pv: np.ndarray,
    h: float,
) -> np.ndarray:
    """Step fn over the whole grid in chunks; returns the N x rows trajectory (start first)."""
    steps = len(u)
    pad = (-steps) % CHUNK
    if pad:
        u = np.vstack([u, np.repeat(u[-1:], pad, axis=0)])
        d = np.vstack([d, np.repeat(d[-1:], pad, axis=0)])
    out = []
    z = ca.DM(z0)
    pdm = ca.DM(pv)
    for c in range(0, steps + pad, CHUNK):
        z, sel = fn(z, u[c : c + CHUNK].T, d[c : c + CHUNK].T, pdm, h)
        out.append(np.array(sel).T)
    first = np.asarray(z0, float)[list(rows)]
    return np.vstack([first[None, :]] + out)[: steps + 1]


@dataclass
class SimOut:
    """Simulated outputs (N x 3: x_n as recorded, phi1, phi2), their sensitivities, and the
    six states of Eq. (1) (x_n, phi1, phi2 and their rates; x_n not delayed)."""

    y: np.ndarray
    dy: np.ndarray  # N x 3 x n_groups
    states: np.ndarray
    names: tuple[str, ...]


def simulate_outputs(
    effects: tuple[str, ...],
    params: Params,
    data: Data,
    groups: tuple[tuple[str, ...], ...] = (),
) -> SimOut:
    """Simulate the candidate on the record's inputs; outputs drift-filtered like the data.

    ``groups`` are the parameters (tied keys per group) whose sensitivities are wanted; the
    second mode may be given modally (``m_2, f_2, zeta_2``), the delay ``tau_d`` acts on the
    recorded x_n only.
    """
    model = candidate_model(tuple(e for e in effects if e != "measurement_delay"))
    modal = "f_2" in params
    params = modal_to_physical(params)
    n = len(data)
    ode_groups: list[tuple[str, ...]] = []
    for g in groups:
        if g[0] in ("tau_d", "f_2", "zeta_2") or (modal and g[0] == "m_2"):
            continue
        ode_groups.append(g)
    if modal and any(g[0] in MODAL_KEYS for g in groups):
        ode_groups += [("m_2",), ("k_2",), ("b_2",)]
    fn, rows = _sim_function(model, tuple(ode_groups))
    nx = len(model.states)
    ng = len(ode_groups)
    x0 = initial_state(model, params, data)
    z0 = np.concatenate([x0, np.zeros(nx * ng)])
    u_mid = 0.5 * (data.u[:-1] + data.u[1:])
    d_mid = 0.5 * (data.d[:-1] + data.d[1:])
    pv = np.array(param_values(model, params))
    z = _run_chunks(fn, rows, z0, u_mid, d_mid, pv, 1.0 / data.fs)
    states = z[:, :6]
    y = states[:, :3].copy()
    sens = z[:, 6:].reshape(n, ng, 3).transpose(0, 2, 1) if ng else np.zeros((n, 3, 0))
    col = {g[0]: sens[:, :, j] for j, g in enumerate(ode_groups)}
    delay = "measurement_delay" in effects
    if delay:
        tau = params["tau_d"]
        y[:, 0] = delayed(states[:, 0], tau, data.fs)
        for c in col.values():
            c[:, 0] = delayed(c[:, 0], tau, data.fs)
        dtau = np.zeros((n, 3))
        dtau[:, 0] = -delayed(states[:, 3], tau, data.fs)
        col["tau_d"] = dtau
    if modal and "k_2" in col:
        w = 2 * np.pi * params["f_2"]
        m2, z2 = params["m_2"], params["zeta_2"]
        ck, cb = col["k_2"], col["b_2"]
        col["m_2"] = col["m_2"] + w**2 * ck + 2 * z2 * w * cb
        col["f_2"] = 2 * np.pi * (2 * m2 * w * ck + 2 * z2 * m2 * cb)
        col["zeta_2"] = 2 * m2 * w * cb
    cols = [col[g[0]] for g in groups]
    dy = np.stack(cols, axis=2) if cols else np.zeros((n, 3, 0))
    y = remove_drift(y, data.fs)
    if dy.shape[2]:
        dy = remove_drift(dy, data.fs)
    return SimOut(y, dy, states, tuple(str(q) for q in model.states[:6]))


# --------------------------------------------------------------------------------------
# output-error fit
# --------------------------------------------------------------------------------------


@dataclass
class Fit:
    """A fitted candidate: its parameter set, cost, residual scales and standard errors."""

    effects: tuple[str, ...]
    params: Params
    groups: tuple[tuple[str, ...], ...]
    cost: float
    std: dict[str, float]
    iterations: int
    sim: SimOut
    converged: bool


def _scale(key: str, value: float) -> float:
    typical = {
        "tau_c1": 1e-2,
        "tau_c2": 1e-2,
        "T_a1": 1e-3,
        "T_a2": 1e-3,
        "tau_d": 1e-3,
        "m_2": 0.1,
        "zeta_2": 0.05,
    }
    return max(abs(value), typical.get(key, 1e-12 + abs(value)))


def weighted_residual(
    y_sim: np.ndarray, data: Data, weights: np.ndarray, mask: np.ndarray
) -> np.ndarray:
    """Rows (y_meas - y_sim) / sigma_channel on the masked samples, channels stacked."""
    return ((data.y[mask] - y_sim[mask]) * weights[None, :]).ravel(order="F")


def output_error_fit(
    effects: tuple[str, ...],
    start: Params,
    data: Data,
    groups: tuple[tuple[str, ...], ...],
    weights: np.ndarray,
    max_iter: int = 6,
    tol: float = 3e-3,
    early_stop: float = 0.0,
    reference: float | None = None,
) -> Fit:
    """Levenberg-Marquardt on the training samples: nominal and effect parameters together.

    The Jacobian comes from one sensitivity simulation per accepted step; trial steps are
    checked with a plain simulation.  With a ``reference`` cost (the baseline's), the fit
    ends early when it does not beat it by the fraction ``early_stop`` after two steps while
    its steps have become small: such a candidate cannot help.
    """
    params = dict(start)
    mask = data.train
    lam = 1e-3

    def cost_of(p: Params) -> float:
        sim = simulate_outputs(effects, p, data)
        r = weighted_residual(sim.y, data, weights, mask)
        return float(r @ r) if np.all(np.isfinite(r)) else np.inf

    sim = simulate_outputs(effects, params, data, groups)
    r = weighted_residual(sim.y, data, weights, mask)
    cost = float(r @ r) if np.all(np.isfinite(r)) else np.inf
    it = 0
    converged = False
    scales = np.array([_scale(g[0], params[g[0]]) for g in groups])
    jac = np.zeros((len(r), len(groups)))
    stale = False  # sim holds outputs, not sensitivities, at the current parameters
    for it in range(1, max_iter + 1):
        jac = -np.column_stack(
            [(sim.dy[mask, :, j] * weights[None, :]).ravel(order="F") for j in range(len(groups))]
        )
        if not np.all(np.isfinite(jac)):
            break
        js = jac * scales[None, :]
        jtj = js.T @ js
        g = js.T @ r
        accepted = False
        rel = 0.0
        for _ in range(5):
            a = jtj + lam * np.diag(np.diag(jtj) + 1e-12 * np.trace(jtj))
            try:
                step = -np.linalg.solve(a, g) * scales
            except np.linalg.LinAlgError:
                lam *= 8
                continue
            if not np.all(np.isfinite(step)):
                lam *= 8
                continue
            trial = dict(params)
            for keys, dv in zip(groups, step, strict=True):
                v = params[keys[0]] + dv
                lo, hi = bounds(keys[0], start, data.fs)
                v = min(max(v, lo), hi)
                for k in keys:
                    trial[k] = float(v)
            cost_t = cost_of(trial)
            if cost_t < cost:
                rel = (cost - cost_t) / cost
                params, cost = trial, cost_t
                lam = max(lam / 4, 1e-7)
                accepted = True
                break
            lam *= 8
        # a candidate that does not beat the reference clearly after two steps while its
        # steps have become small cannot help (a first step may still be above it: the
        # nominal parameters were fitted without the effect)
        hopeless = (
            reference is not None and it >= 2 and cost > (1 - early_stop) * reference and rel < 0.1
        )
        if not accepted or rel < tol or it == max_iter or hopeless:
            converged = not accepted or rel < tol
            stale = accepted
            break
        sim = simulate_outputs(effects, params, data, groups)
        r = weighted_residual(sim.y, data, weights, mask)
    if stale:
        # outputs at the final parameters; the Jacobian of the step before stands for theirs
        sim = simulate_outputs(effects, params, data, groups=())
        sim.dy = np.zeros((len(data), 3, 0))
        r = weighted_residual(sim.y, data, weights, mask)
    std = standard_errors(jac, scales, r, cost, groups)
    return Fit(effects, params, groups, cost, std, it, sim, converged)


def standard_errors(
    jac: np.ndarray,
    scales: np.ndarray,
    r: np.ndarray,
    cost: float,
    groups: tuple[tuple[str, ...], ...],
) -> dict[str, float]:
    """Standard errors from the Gauss-Newton covariance, inflated by the residual's
    correlation length; NaN where the covariance cannot be formed (a singular or non-finite
    Jacobian, an SVD that does not converge)."""
    std: dict[str, float] = {k: float("nan") for keys in groups for k in keys}
    if not (groups and jac.size and np.all(np.isfinite(jac)) and np.isfinite(cost)):
        return std
    dof = max(len(r) - len(groups), 1)
    sigma2 = cost / dof
    js = jac * scales[None, :]
    try:
        cov = np.linalg.pinv(js.T @ js) * sigma2
    except (np.linalg.LinAlgError, ValueError):
        return std
    # residuals are coloured: inflate by their correlation length
    corr = _correlation_length(r) if np.all(np.isfinite(r)) else float("nan")
    for j, keys in enumerate(groups):
        for k in keys:
            std[k] = float(scales[j] * np.sqrt(max(cov[j, j], 0.0) * corr))
    return std


def _correlation_length(r: np.ndarray, max_lag: int = 400) -> float:
    """Samples per independent residual: 1 + 2 sum of the residual's autocorrelation."""
    r = r - r.mean()
    n = len(r)
    spec = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(spec * np.conj(spec))[: min(max_lag, n)]
    if acf[0] <= 0:
        return 1.0
    rho = acf / acf[0]
    below = np.nonzero(rho < 0.05)[0]
    stop = int(below[0]) if len(below) else len(rho)
    return float(1.0 + 2.0 * np.sum(rho[1:stop]))


# --------------------------------------------------------------------------------------
# equation-error start (Eqs. (14)-(23), all three equations, optional linear effect columns)
# --------------------------------------------------------------------------------------

_GEOM_CACHE: dict[str, ca.Function] = {}


def _geometry() -> ca.Function:
    if "g" not in _GEOM_CACHE:
        syms = [s.L1, s.L2, s.alpha1, s.alpha2, s.xi1, s.xi2, s.xid1, s.xid2]
        _GEOM_CACHE["g"] = quantities(paper_model(), syms, "geometry")
    return _GEOM_CACHE["g"]


@dataclass
class EquationError:
    """The per-equation regression: targets, columns and the training/test masks."""

    rows: dict[str, np.ndarray]  # equation -> N x ncol matrix of columns
    target: dict[str, np.ndarray]  # equation -> N target
    names: list[str]
    cable_terms: dict[str, np.ndarray]  # xi_i / L_i, xid_i / L_i, cos(alpha_i)


def equation_error_system(data: Data, params: Params) -> EquationError:
    """Columns of the three equations of Eq. (1), each filtered by the same low-pass."""
    f = data.filt
    n = len(data)
    states = np.vstack(
        [f["x_n"][0], f["phi1"][0], f["phi2"][0], f["x_n"][1], f["phi1"][1], f["phi2"][1]]
    )
    geo = _geometry().map(n)
    pv = np.tile(np.array([params[k] for k in (str(p) for p in paper_model().params)])[:, None], n)
    q = np.array(geo(states, np.zeros((2, n)), np.zeros((3, n)), pv)).T
    L1, L2, a1, a2, xi1, xi2, xid1, xid2 = q.T
    c1, c2 = np.cos(a1), np.cos(a2)
    i1f = filtered_derivatives(data.u[:, 0], data.fs, _cutoff(data), nder=1)
    i2f = filtered_derivatives(data.u[:, 1], data.fs, _cutoff(data), nder=1)
    wf = filtered_derivatives(data.d[:, 2], data.fs, _cutoff(data), nder=0)[0]
    m, k, b = params["m"], params["k"], params["b"]
    r1, r2 = params["r_1"], params["r_2"]
    names = ["k_L", "b_L", "k_t1", "I_1", "b_M1", "k_t2", "I_2", "b_M2"]
    z = np.zeros(n)
    beam_t = m * f["x_n"][2] + b * (f["x_n"][1] - f["x"][1]) + k * (f["x_n"][0] - f["x"][0]) - wf
    beam = np.column_stack(
        [c2 * xi2 / L2 - c1 * xi1 / L1, c2 * xid2 / L2 - c1 * xid1 / L1, z, z, z, z, z, z]
    )
    d1 = np.column_stack(
        [xi1 / L1, xid1 / L1, -i1f[0] / r1, f["phi1"][2] / r1, f["phi1"][1] / r1, z, z, z]
    )
    d2 = np.column_stack(
        [xi2 / L2, xid2 / L2, z, z, z, i2f[0] / r2, -f["phi2"][2] / r2, -f["phi2"][1] / r2]
    )
    return EquationError(
        rows={"beam": beam, "drive1": d1, "drive2": d2},
        target={"beam": beam_t, "drive1": z.copy(), "drive2": z.copy()},
        names=names,
        cable_terms={
            "xi1/L1": xi1 / L1,
            "xi2/L2": xi2 / L2,
            "xid1/L1": xid1 / L1,
            "xid2/L2": xid2 / L2,
            "cos1": c1,
            "cos2": c2,
            "di1": i1f[1],
            "di2": i2f[1],
            "sign1": np.sign(f["phi1"][1]),
            "sign2": np.sign(f["phi2"][1]),
        },
    )


def _cutoff(data: Data) -> float:
    return min(60.0, 0.3 * data.fs)


def equation_error_fit(
    data: Data,
    params: Params,
    extra: dict[str, list[tuple[str, np.ndarray]]] | None = None,
    slack: bool = False,
) -> tuple[Params, dict[str, np.ndarray], dict[str, float]]:
    """k_L, b_L and the drive parameters by weighted linear LS on the training samples.

    Drive rows are divided by the pulley radius (units of force, like the beam row); rows
    are reweighted once by each equation's residual RMS.  Returns the parameter set and the
    per-equation residuals over the whole record, and the coefficients of the ``extra``
    columns (equation -> [(name, column)]) fitted together with the nominal ones.  With
    ``slack`` a cable's force columns are zero where its computed tension is negative (the
    cable_slack effect; the active set is iterated from ``params``).
    """
    ee = equation_error_system(data, params)
    extra = extra or {}
    extra_names = [name for cols in extra.values() for name, _ in cols]
    for e in ee.rows:
        add = np.zeros((len(data), len(extra_names)))
        for name, col in extra.get(e, []):
            add[:, extra_names.index(name)] = col
        ee.rows[e] = np.hstack([ee.rows[e], add])
    mask = data.train
    wts = {"beam": 1.0, "drive1": 1.0, "drive2": 1.0}
    theta = None
    ct = ee.cable_terms
    k_l, b_l = params["k_L"], params["b_L"]
    for _ in range(5 if slack else 2):
        if slack:
            taut = [k_l * ct[f"xi{i}/L{i}"] + b_l * ct[f"xid{i}/L{i}"] > 0 for i in (1, 2)]
            a1, a2 = taut[0].astype(float), taut[1].astype(float)
            c1, c2 = ct["cos1"], ct["cos2"]
            for j, (q1, q2) in enumerate((("xi1/L1", "xi2/L2"), ("xid1/L1", "xid2/L2"))):
                ee.rows["beam"][:, j] = c2 * a2 * ct[q2] - c1 * a1 * ct[q1]
                ee.rows["drive1"][:, j] = a1 * ct[q1]
                ee.rows["drive2"][:, j] = a2 * ct[q2]
        a = np.vstack([ee.rows[e][mask] * wts[e] for e in wts])
        y = np.concatenate([ee.target[e][mask] * wts[e] for e in wts])
        theta, *_ = np.linalg.lstsq(a, y, rcond=None)
        for e in wts:
            res = ee.target[e][mask] - ee.rows[e][mask] @ theta
            rms = float(np.sqrt(np.mean(res**2)))
            wts[e] = 1.0 / max(rms, 1e-12)
        k_l, b_l = float(theta[0]), float(theta[1])
    assert theta is not None
    out = dict(params)
    for name, v in zip(ee.names, theta[: len(ee.names)], strict=True):
        lo = LOWER.get(name, 1e-6 * abs(params[name]))
        out[name] = float(v) if v > lo else float(max(lo, 0.05 * abs(params[name])))
    residuals = {e: ee.target[e] - ee.rows[e] @ theta for e in wts}
    coeffs = {name: float(v) for name, v in zip(extra_names, theta[len(ee.names) :], strict=True)}
    return out, residuals, coeffs
