"""The output-error refit of a candidate: least squares on the simulated record.

The nominal parameters and the effect parameters are fitted together on the training samples
by Levenberg-Marquardt (steps clipped into the ranges of `bounds`), its Jacobian the forward
sensitivities of the simulated outputs (`cabledamp.diagnosis.outputs.simulate_outputs`).
Standard errors come from the final Jacobian, inflated by the residual's correlation length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cabledamp.core.params import Params
from cabledamp.diagnosis.outputs import SimOut, simulate_outputs, weighted_residual
from cabledamp.diagnosis.record import Data

# parameters identified from the record (geometry and beam are known from the parameter file)
NOMINAL_FREE: tuple[str, ...] = ("k_L", "b_L", "I_1", "I_2", "b_M1", "b_M2", "k_t1", "k_t2")

# lower and upper bounds of the fitted parameters (more in `bounds`)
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


def _scale(key: str, value: float) -> float:
    """A parameter's size: steps and standard errors are formed in parameters divided by it."""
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
    ends early when it stays above it while its steps gain little, or does not beat it by the
    fraction ``early_stop`` once its steps have become small: such a candidate cannot help.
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
        # a candidate that is not closing in on the reference fast, or does not beat it
        # clearly after two steps while its steps have become small, cannot help
        hopeless = reference is not None and (
            (it == 1 and cost > reference and rel < 0.3)
            or (it >= 2 and cost > (1 - early_stop) * reference and rel < 0.1)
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
