"""The output-error refit of a candidate: least squares on the simulated record.

The nominal parameters and the effect parameters are fitted together on the training samples
by ``scipy.optimize.least_squares`` (trust-region reflective, within the ranges of `bounds`),
its Jacobian the forward sensitivities of the simulated outputs
(`cabledamp.diagnosis.outputs.simulate_outputs`).  Standard errors come from the final
Jacobian, inflated by the residual's correlation length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import OptimizeResult, least_squares
from threadpoolctl import threadpool_limits

from cabledamp.core.params import Params
from cabledamp.derivation.effects import FIT, FitSpec
from cabledamp.diagnosis.outputs import SimOut, simulate_outputs, weighted_residual
from cabledamp.diagnosis.record import Data

# parameters identified from the record (geometry and beam are known from the parameter file)
NOMINAL_FREE: tuple[str, ...] = ("k_L", "b_L", "I_1", "I_2", "b_M1", "b_M2", "k_t1", "k_t2")

# lower bounds of the nominal parameters fitted (the effects' ranges are in their records)
LOWER: dict[str, float] = {"b_L": 0.0, "b_M1": 0.0, "b_M2": 0.0}
TRIALS = 5  # trial points (plain simulations) budgeted per iteration


def _spec_of(key: str) -> FitSpec | None:
    return next((spec for spec in FIT.values() if key in spec.fitted), None)


def bounds(key: str, start: Params, fs: float) -> tuple[float, float]:
    """Range a fitted parameter may take: an effect's from its record
    (`cabledamp.derivation.effects.FitSpec`), else at least 1e-3 of its start.

    A current-loop time constant is kept above 0.6 sample periods (its record): the lag state
    is stepped by RK4 with the sample period, stable for h/T_a < 2.78, and a shorter lag is
    invisible at this sampling rate anyway.  A second bending mode lies above 1.5 times the
    first (the beam alone, sqrt(k/m)) and below 0.4 fs.
    """
    if key.startswith("term_"):
        return -np.inf, np.inf
    spec = _spec_of(key)
    if spec is None:
        return LOWER.get(key, 1e-3 * abs(start[key])), np.inf
    if key in spec.frequency_span:
        lo_beam, hi_fs = spec.frequency_span[key]
        f_beam = np.sqrt(start["k"] / start["m"]) / (2 * np.pi)
        return lo_beam * f_beam, hi_fs * fs
    lo = spec.lower.get(key, 1e-3 * abs(start[key]))
    if key in spec.lower_samples:
        lo = spec.lower_samples[key] / fs
    return lo, spec.upper.get(key, np.inf)


def typical_scale(key: str, value: float) -> float:
    """A parameter's size (its record's typical magnitude where larger): the standard errors
    are formed in parameters divided by it."""
    spec = _spec_of(key)
    typical = spec.scale.get(key, 0.0) if spec is not None else 0.0
    return max(abs(value), typical or 1e-12 + abs(value))


def _inside(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """x clipped into the bounds and kept off them by the relative margin at which
    least_squares' trust-region reflective method starts (1e-10)."""
    margin = 1e-10 * np.maximum(1.0, np.abs(np.where(np.isfinite(lo), lo, 0.0)))
    lo_in = lo + margin
    margin = 1e-10 * np.maximum(1.0, np.abs(np.where(np.isfinite(hi), hi, 0.0)))
    hi_in = hi - margin
    return np.minimum(np.maximum(x, lo_in), hi_in)


@dataclass
class Fit:
    """A fitted candidate: its parameter set, cost, standard errors and outputs.

    ``iterations`` counts the Jacobians formed; ``converged`` says the fit ended on a step that
    gained less than its tolerance, or found no lower cost within its budget of trial points.
    """

    effects: tuple[str, ...]
    params: Params
    groups: tuple[tuple[str, ...], ...]
    cost: float
    std: dict[str, float]
    iterations: int
    sim: SimOut
    converged: bool


@dataclass
class _Point:
    """A simulated parameter vector: outputs (with sensitivities or not), residual, cost."""

    x: np.ndarray
    sim: SimOut
    r: np.ndarray
    cost: float


@dataclass(frozen=True)
class _Stops:
    """When the fit ends: after ``max_iter`` Jacobians, after a step that lowers the cost by
    less than the fraction ``tol``, or when it cannot beat a ``reference`` cost."""

    max_iter: int
    tol: float
    early_stop: float
    reference: float | None

    def small(self, cost: float, before: float) -> bool:
        return bool(before - cost < self.tol * before)

    def ends(self, it: int, cost: float, before: float) -> bool:
        """After the step of iteration ``it`` from cost ``before`` to ``cost``."""
        rel = (before - cost) / before
        # a candidate that does not beat the reference clearly after two steps while its
        # steps have become small cannot help (a first step may still be above it: the
        # nominal parameters were fitted without the effect)
        ref = self.reference
        hopeless = ref is not None and it >= 2 and cost > (1 - self.early_stop) * ref and rel < 0.1
        return self.small(cost, before) or it >= self.max_iter or hopeless


class _Refit:
    """Residuals, Jacobian and stops of one output-error fit, for least_squares.

    Every point is simulated once: plainly as a trial point, with sensitivities where a
    Jacobian is formed (the start, and each point least_squares steps to).  The stops are
    decided where least_squares asks for the Jacobian of the point it stepped to: the step's
    cost decrease and the iteration count are known there, and a point the fit ends at needs
    no sensitivity simulation (the Jacobian before stands for its own, also for the standard
    errors); the callback then ends least_squares.  A trial step that rounds to nothing (the
    trust region shrunk below the parameters' resolution) asks again for the point the fit is
    at: its residual is known and not simulated again.
    """

    def __init__(
        self,
        effects: tuple[str, ...],
        start: Params,
        data: Data,
        groups: tuple[tuple[str, ...], ...],
        weights: np.ndarray,
        stops: _Stops,
    ) -> None:
        self.effects, self.start, self.data = effects, start, data
        self.groups, self.weights, self.stops = groups, weights, stops
        self.last: _Point | None = None  # the point simulated last
        self.current: _Point | None = None  # the point least_squares is at (lowest cost)
        self.before = np.inf  # the cost before the last step
        self.jac = np.zeros((0, len(groups)))  # the last finite Jacobian
        self.jac_at: np.ndarray | None = None  # where the last Jacobian was formed
        self.final_jac = self.jac  # the last Jacobian formed
        self.jacobians = 0
        self.stopped = False  # by the stops or a non-finite Jacobian
        self.small_step = False

    def params(self, x: np.ndarray) -> Params:
        p = dict(self.start)
        for keys, v in zip(self.groups, x, strict=True):
            for k in keys:
                p[k] = float(v)
        return p

    def _simulate(self, x: np.ndarray, sensitivities: bool) -> _Point:
        groups = self.groups if sensitivities else ()
        sim = simulate_outputs(self.effects, self.params(x), self.data, groups)
        r = weighted_residual(sim.y, self.data, self.weights, self.data.train)
        cost = float(r @ r) if np.all(np.isfinite(r)) else np.inf
        self.last = _Point(np.array(x, float), sim, r, cost)
        return self.last

    def begin(self, x0: np.ndarray) -> None:
        """The start, simulated with sensitivities, and its Jacobian."""
        self.current = self._simulate(x0, sensitivities=True)
        if np.isfinite(self.current.cost):
            self._form(self.current)

    def _form(self, point: _Point) -> np.ndarray:
        if point.sim.dy.shape[2] != len(self.groups):
            point = self.current = self._simulate(point.x, sensitivities=True)
        w = self.weights[None, :]
        mask = self.data.train
        jac = -np.column_stack(
            [(point.sim.dy[mask, :, j] * w).ravel(order="F") for j in range(len(self.groups))]
        )
        self.jacobians += 1
        self.jac_at = point.x
        self.final_jac = jac
        if not np.all(np.isfinite(jac)):
            self.stopped = True
            return self.jac
        self.jac = jac
        return jac

    def _known(self, x: np.ndarray) -> _Point | None:
        """The point simulated at exactly ``x``, where it is the last one or the current one."""
        for point in (self.last, self.current):
            if point is not None and np.array_equal(x, point.x):
                return point
        return None

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """least_squares' ``fun``: the weighted residual (a plain simulation of a new point)."""
        point = self._known(x)
        if point is None:
            point = self._simulate(x, sensitivities=False)
        assert self.current is not None
        if point.cost < self.current.cost:
            # the trust-region reflective method steps to a trial point exactly when its cost
            # is below the current one
            self.before, self.current = self.current.cost, point
        return point.r

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """least_squares' ``jac`` at the point it is at."""
        if self.jac_at is not None and np.array_equal(x, self.jac_at):
            return self.jac
        point = self.current
        assert point is not None and np.array_equal(x, point.x)
        if self.stops.ends(self.jacobians, point.cost, self.before):
            self.stopped = True
            self.small_step = self.stops.small(point.cost, self.before)
            return self.jac
        return self._form(point)

    def callback(self, intermediate_result: OptimizeResult) -> None:
        """Ends least_squares once `jacobian` has decided so."""
        if self.stopped:
            raise StopIteration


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
    """Least squares on the training samples: nominal and effect parameters together.

    ``scipy.optimize.least_squares`` (trust-region reflective) within `bounds`, the variables
    scaled by the norms of the Jacobian's columns (Marquardt's scaling, ``x_scale="jac"``),
    with at most ``max_iter`` Jacobians (iterations; one sensitivity simulation each) and a
    plain simulation per trial point.  It stops after a step that lowers the cost by less
    than the fraction ``tol``.  With a ``reference`` cost (the baseline's), the fit ends early
    when it does not beat it by the fraction ``early_stop`` after two steps while its steps
    have become small: such a candidate cannot help.  A start outside the bounds is clipped
    into them.
    """
    lo = np.array([bounds(g[0], start, data.fs)[0] for g in groups], float)
    hi = np.array([bounds(g[0], start, data.fs)[1] for g in groups], float)
    scales = np.array([typical_scale(g[0], start[g[0]]) for g in groups])
    x0 = _inside(np.array([start[g[0]] for g in groups], float), lo, hi)
    refit = _Refit(
        effects, start, data, groups, weights, _Stops(max_iter, tol, early_stop, reference)
    )
    refit.begin(x0)
    status = None
    assert refit.current is not None
    if groups and np.isfinite(refit.current.cost) and not refit.stopped:
        # least_squares' xtol and gtol are measured in the unscaled parameters (k_L ~ 1e4
        # beside I_i ~ 1e-3): off, the trial points are budgeted instead.  Scaled by the
        # parameters' sizes instead of the Jacobian, a start far below a parameter's scale
        # (b_M2 ~ 5e-6 N m s) lets the trust region grow over many iterations.  Its SVD of the
        # tall Jacobian runs on one BLAS thread: threads gain nothing on (3 N) x 11 and, with
        # the cores busy (the workflow's two processes on two cores), make it 25 times slower
        with threadpool_limits(limits=1, user_api="blas"):
            result = least_squares(
                refit.residuals,
                x0,
                jac=refit.jacobian,
                bounds=(lo, hi),
                method="trf",
                x_scale="jac",
                ftol=max(tol, float(np.finfo(float).eps)),  # least_squares needs one > 0
                xtol=None,
                gtol=None,
                max_nfev=1 + TRIALS * max_iter,
                callback=refit.callback,
            )
        status = int(result.status)
    point = refit.current
    std = standard_errors(refit.final_jac, scales, point.r, point.cost, groups)
    converged = refit.small_step or (status is not None and status >= 0)
    params = refit.params(point.x)
    return Fit(effects, params, groups, point.cost, std, refit.jacobians, point.sim, converged)


def standard_errors(
    jac: np.ndarray,
    scales: np.ndarray,
    r: np.ndarray,
    cost: float,
    groups: tuple[tuple[str, ...], ...],
) -> dict[str, float]:
    """Standard errors from the Gauss-Newton covariance, inflated by the residual's
    correlation length; NaN where the covariance cannot be formed (a singular or non-finite
    Jacobian, an SVD that does not converge).

    The base parameters an effect frees (`FitSpec.also_free`: the tip mass with a second
    mode) change the realization of the model, not what the record shows of the effect: the
    other parameters' errors are formed with them held, theirs with all free."""
    std: dict[str, float] = {k: float("nan") for keys in groups for k in keys}
    if not (groups and jac.size and np.all(np.isfinite(jac)) and np.isfinite(cost)):
        return std
    dof = max(len(r) - len(groups), 1)
    sigma2 = cost / dof
    js = jac * scales[None, :]
    freed = {k for spec in FIT.values() for k in spec.also_free}
    held = [j for j, g in enumerate(groups) if g[0] in freed]
    rest = [j for j in range(len(groups)) if j not in held]
    try:
        cov = np.linalg.pinv(js.T @ js) * sigma2
        if held and rest:
            part = np.linalg.pinv(js[:, rest].T @ js[:, rest]) * sigma2
            cov[np.ix_(rest, rest)] = part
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


def nominal_groups() -> tuple[tuple[str, ...], ...]:
    """The nominal parameters identified from the record, one group each."""
    return tuple((k,) for k in NOMINAL_FREE)


def effect_groups(name: str, data: Data) -> tuple[tuple[str, ...], ...]:
    """An effect's fitted keys as its record gives them, one group each; a per-drive pair
    shares one value when only one drive is excited; then the base parameters it frees."""
    spec = FIT[name]
    pair = spec.per_drive
    tied = pair is not None and not (data.excited[0] and data.excited[1])
    groups: tuple[tuple[str, ...], ...] = tuple(
        (k,) for k in spec.fitted if not (tied and pair is not None and k in pair)
    )
    if tied and pair is not None:
        groups = (pair,) + groups
    return groups + tuple((k,) for k in spec.also_free)


def model_groups(effects: tuple[str, ...], data: Data) -> tuple[tuple[str, ...], ...]:
    """The groups of a model's fit: the nominal parameters, then each effect's."""
    groups = nominal_groups()
    for e in effects:
        groups += effect_groups(e, data)
    return groups


def variant_groups(
    name: str, effects: tuple[str, ...], data: Data, free: tuple[str, ...], own: bool = False
) -> tuple[tuple[str, ...], ...]:
    """The groups of a candidate's refit (``own``: of its effect only) with only ``free`` of
    the base parameters its effect frees (`FitSpec.also_free`) left free."""
    dropped = set(FIT[name].also_free) - set(free)
    groups = effect_groups(name, data) if own else model_groups(effects, data)
    return tuple(g for g in groups if g[0] not in dropped)
