"""The model in closed loop with the controller that ran, against a closed-loop record.

`LoopSimulator` runs a parameter set (Eqs. (1)-(6) with its effects) in closed loop with the
embedded controller -- the same translated step at its T_s, with its I/O delay -- driven by
the measured tip force, the controller seeing the recorded cart position and the model's own
sensors.  The outputs are the recorded channels x_n, phi1, phi2, i1, i2, drift removed like the
record's.  `fit_loop` refits a parameter subset by least squares on the training blocks, every
channel divided by the noise its sensor leaves there (`noise_model`), so that a perfect model
scores 1 per channel on held-out data.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares
from threadpoolctl import threadpool_limits

from cabledamp.control.embedded import EmbeddedController
from cabledamp.control.embedded_loop import (
    MAX_DELAY_SAMPLES,
    EmbeddedLoop,
    MeasurementChanges,
    embedded_loop,
)
from cabledamp.core.params import Params
from cabledamp.core.sensors import Sensors, quantize
from cabledamp.derivation.effects import active_effects, build_model
from cabledamp.derivation.model import Model
from cabledamp.diagnosis import refit
from cabledamp.diagnosis.loop_record import (
    CHANNELS,
    COMPARED_FROM_HZ,
    COMPARED_UP_TO_HZ,
    LoopRecord,
    compared,
)
from cabledamp.diagnosis.outputs import NUMERICAL_ERRORS, modal_to_physical
from cabledamp.numerics.signals import white_level
from cabledamp.numerics.simulate import Trajectory, cable_forces, measured_x_n

CURRENT_SENSOR_SHARE = 0.5  # the current readings' own noise: at most this share of their white RMS
NOISE_SEEDS = (101, 202)  # the realizations of sensor noise the noise model averages
# RK4 sub-steps per sample of the fits' loop: against 4 the outputs differ by < 0.1 % of the
# noise floor (bundled stand, with a current-loop lag, with a 46 Hz second mode), at 0.4 of
# the run time; 2 keep a second mode up to 0.4 fs and a lag down to 0.6 samples stable
LOOP_SUBSTEPS = 2
MAX_FIT_RUNS = 120  # closed-loop runs one fit may take (finite-difference Jacobians)
FD_STEP = 1e-3  # the finite-difference step in scaled parameters
# the baseline's fit ends when a step lowers its cost by less than this share: its held-out
# score moves by less than 1 % past it (records of a lag, of friction, of no effect) and it
# takes half the runs.  A candidate's fit keeps least squares' own tolerance: its cost is
# mostly what the current noise model leaves unexplained, and an effect's parameter moves
# it by less than that share
BASELINE_FTOL = 1e-3
# the spread of the nominal parameters about the parameter file's values (relative, 1 sigma):
# the file's are identified on the stand (Sec. 2.1), the closed-loop record refines them
PRIOR_SPREAD = 0.15
# and the range they may take about them: a missing effect is not absorbed by an implausible
# inertia or damping (a dry friction by a five-fold rotor inertia)
NOMINAL_RANGE = (0.5, 2.0)


class LoopSimulator:
    """Closed-loop runs of one controller on one record, a loop function per effect set."""

    def __init__(self, ctrl: EmbeddedController, rec: LoopRecord, io_delay: int | None = None):
        self.ctrl = ctrl
        self.rec = rec
        self.io_delay = io_delay
        self._loops: dict[tuple[str, ...], tuple[Model, EmbeddedLoop]] = {}
        self.runs = 0

    def __getstate__(self) -> dict:
        """Sent to a worker process without the loop functions: serialized they are some
        hundred megabytes, rebuilt (the machine code from the cache folder) under a second."""
        state = self.__dict__.copy()
        state["_loops"] = {}
        return state

    def _loop(self, params: Params) -> tuple[Model, EmbeddedLoop]:
        key = active_effects(params)
        if key not in self._loops:
            model = build_model(params)
            self._loops[key] = (
                model,
                embedded_loop(
                    model, self.ctrl, params, LOOP_SUBSTEPS, self.io_delay, compile_c=True
                ),
            )
        return self._loops[key]

    def _run(
        self,
        params: Params,
        sensor_noise: np.ndarray | None,
        steps: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> tuple[Model, Trajectory, np.ndarray]:
        model, loop = self._loop(params)
        rec = self.rec
        n = len(rec)
        mask = np.zeros((n, 4))
        mask[:, 3] = 1.0
        values = np.zeros((n, 4))
        values[:, 3] = rec.x

        def force(tt: np.ndarray) -> np.ndarray:
            return np.interp(tt, rec.t - rec.t[0], rec.w)

        changes = MeasurementChanges(sensor_noise, values, mask, steps)
        run = loop.run(params, n, force, None, changes)
        self.runs += 1
        traj = Trajectory(rec.t - rec.t[0], run.x, tuple(str(s) for s in model.states))
        return model, traj, run.u

    def channels(
        self,
        params: Params,
        sensor_noise: np.ndarray | None = None,
        steps: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> np.ndarray:
        """The recorded channels the model gives (N x 5, CHANNELS), drift not yet removed;
        ``sensor_noise`` (N x 3) is what the controller's x_n, phi1, phi2 readings carry
        before they are rounded to ``steps`` (the sensors', `Sensors.steps`)."""
        model, traj, u = self._run(params, sensor_noise, steps)
        out = np.column_stack(
            [measured_x_n(model, params, traj), traj["phi1"], traj["phi2"], u[:, 0], u[:, 1]]
        )
        if not np.all(np.isfinite(out)):
            raise FloatingPointError("the closed loop does not stay finite")
        return out

    def tensions(self, params: Params) -> np.ndarray:
        """The cable tensions F_1, F_2 (N x 2) of the model in this record's loop."""
        model, traj, _ = self._run(params, None)
        return cable_forces(params, traj, model)

    def outputs(self, params: Params) -> np.ndarray:
        """`channels` as compared with the record."""
        return compared(self.channels(params), self.rec.fs)


@dataclass(frozen=True)
class NoiseModel:
    """What each channel's sensors leave between a right model and the record (held out).

    ``sensor_rms``: the white noise on x_n, phi1, phi2 (fed back through the loop) and on the
    current readings (not fed back), estimated from the record's spectrum; ``residual_rms``:
    the RMS a model without error leaves per channel, from the model run with that much noise
    in its sensors (the average of `NOISE_SEEDS`); ``gap_floor``: that as a gap (over the
    record's RMS)."""

    sensor_rms: np.ndarray
    residual_rms: np.ndarray
    gap_floor: np.ndarray


def noise_model(sim: LoopSimulator, params: Params, clean: np.ndarray) -> NoiseModel:
    """The noise model of the record with the model ``params`` (its clean outputs ``clean``).

    The current readings' own noise is hard to tell apart from the noise the loop feeds into
    them; it is taken as the part of their white level the loop does not explain, at most
    `CURRENT_SENSOR_SHARE` of it.  The sensors' readings are rounded to their steps as the
    stand's were (`Sensors.steps`), the white noise fed before the rounding the record's white
    level less the steps' q^2/12."""
    rec = sim.rec
    n = len(rec)
    sensor = rec.white_rms.copy()
    # the readings are rounded to the sensors' steps: their white level holds q^2/12 already
    steps = Sensors.of(params).steps
    quant = np.array([q * q / 12.0 for q in steps])
    own_noise = np.sqrt(np.maximum(sensor[:3] ** 2 - quant, 0.0))
    runs = []
    for seed in NOISE_SEEDS:
        rng = np.random.default_rng(seed)
        fed = rng.standard_normal((n, 3)) * own_noise[None, :]
        runs.append((rng, fed, sim.channels(params, fed, steps)))
    for j in (3, 4):
        fed_white = float(np.mean([white_level(noisy[:, j], rec.fs) for _, _, noisy in runs]))
        own = min(max(sensor[j] ** 2 - fed_white, 0.0), (CURRENT_SENSOR_SHARE * sensor[j]) ** 2)
        sensor[j] = np.sqrt(own)
    squares = []
    for rng, fed, noisy in runs:
        reading = noisy.copy()
        for j in range(3):
            reading[:, j] = quantize(reading[:, j] + fed[:, j], steps[j])
        reading[:, 3:] += rng.standard_normal((n, 2)) * sensor[None, 3:]
        diff = compared(reading, rec.fs) - clean
        squares.append(np.mean(diff[rec.test] ** 2, axis=0))
    resid = np.sqrt(np.mean(squares, axis=0))
    return NoiseModel(sensor, resid, resid / np.maximum(rec.scale(), 1e-30))


@dataclass(frozen=True)
class LoopFit:
    """A parameter set fitted in closed loop, its outputs and scores."""

    effects: tuple[str, ...]
    params: Params
    free: tuple[str, ...]
    outputs: np.ndarray  # N x 5, drift removed
    score: float  # held-out mean squared residual in noise units (1: the noise floor)
    channel_scores: dict[str, float]
    gaps: dict[str, float]  # held-out RMS(sim - record) / RMS(record) per channel
    std: dict[str, float] = field(default_factory=dict)  # standard errors of the free keys
    # d(training residuals)/d(key) at the fit, per free key (what later fits may reuse)
    slopes: dict[str, np.ndarray] = field(default_factory=dict, repr=False, compare=False)

    @property
    def gap(self) -> float:
        """The x_n gap on held-out blocks."""
        return self.gaps["x_n"]


def score(
    rec: LoopRecord,
    noise: NoiseModel,
    outputs: np.ndarray,
    effects: tuple[str, ...],
    params: Params,
    free: tuple[str, ...] = (),
    std: dict[str, float] | None = None,
) -> LoopFit:
    """Held-out scores of a model's outputs."""
    r = (outputs - rec.measured)[rec.test] / noise.residual_rms[None, :]
    per = np.mean(r**2, axis=0)
    rms = np.sqrt(np.mean((outputs - rec.measured)[rec.test] ** 2, axis=0))
    gaps = rms / np.maximum(rec.scale(), 1e-30)
    return LoopFit(
        effects=effects,
        params=params,
        free=free,
        outputs=outputs,
        score=float(np.mean(per)),
        channel_scores={c: float(v) for c, v in zip(CHANNELS, per, strict=True)},
        gaps={c: float(v) for c, v in zip(CHANNELS, gaps, strict=True)},
        std=std or {},
    )


def _bounds(key: str, around: Params, fs: float) -> tuple[float, float]:
    lo, hi = refit.bounds(key, around, fs)
    if key == "tau_d":  # the loop keeps MAX_DELAY_SAMPLES past samples
        hi = min(hi, (MAX_DELAY_SAMPLES - 1) / fs)
    if key in refit.NOMINAL_FREE or key == "m":
        lo, hi = max(lo, NOMINAL_RANGE[0] * around[key]), min(hi, NOMINAL_RANGE[1] * around[key])
    return lo, hi


def correlation_samples(fs: float) -> float:
    """Samples per independent one of a residual in the compared band (fs / (2 bandwidth))."""
    return max(1.0, fs / (2.0 * (min(COMPARED_UP_TO_HZ, 0.4 * fs) - COMPARED_FROM_HZ)))


class _Problem:
    """The fit's residuals and their Jacobian: finite differences for the keys not held in
    ``frozen`` (slopes of an earlier fit, reused: a later fit then costs one run per
    iteration and per fresh key instead of one per key)."""

    def __init__(self, residual: Callable[[np.ndarray], np.ndarray], frozen: np.ndarray | None):
        self.residual = residual
        self.frozen = frozen  # columns (nan where computed afresh), in theta units
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        f = self.residual(theta)
        self._last = (theta.copy(), f)
        return f

    def jac(self, theta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        if self._last is not None and np.array_equal(self._last[0], theta):
            f0 = self._last[1]
        else:
            f0 = self(theta)
        J = np.empty((f0.size, theta.size))
        for i in range(theta.size):
            if self.frozen is not None and np.all(np.isfinite(self.frozen[:, i])):
                J[:, i] = self.frozen[:, i]
                continue
            h = FD_STEP * max(1.0, abs(theta[i]))
            if theta[i] + h > hi[i]:
                h = -h
            step = theta.copy()
            step[i] += h
            J[:, i] = (self.residual(step) - f0) / h
        return J


def fit_loop(
    sim: LoopSimulator,
    noise: NoiseModel,
    start: Params,
    free: tuple[str, ...],
    effects: tuple[str, ...],
    prior: Params | None = None,
    max_runs: int = MAX_FIT_RUNS,
    reuse: dict[str, np.ndarray] | None = None,
    ftol: float = 1e-8,
) -> LoopFit:
    """Least squares of the noise-weighted training residuals over the ``free`` keys.

    ``prior``: the parameter file's values of the nominal keys, which an identification of
    the stand (Sec. 2.1) measured; each free nominal key is held to them with a spread of
    `PRIOR_SPREAD` (a MAP estimate), and its range is set around them.  The residuals of
    the band-limited record are correlated over `correlation_samples`, which weights the
    prior against them and widens the standard errors.  ``reuse``: slopes of an earlier fit
    (`LoopFit.slopes`) for the keys it held; ``ftol``: least squares' relative tolerance on the
    cost."""
    rec = sim.rec
    around = {**start, **(prior or {})}
    scales = np.array([refit.typical_scale(k, start[k]) for k in free])
    lo, hi = np.array([[*_bounds(k, around, rec.fs)] for k in free]).T
    lo, hi = lo / scales, hi / scales
    theta0 = np.clip(np.array([start[k] for k in free]) / scales, lo, hi)
    held = [i for i, k in enumerate(free) if prior is not None and k in refit.NOMINAL_FREE]
    centre = np.array([around[free[i]] for i in held]) / scales[held]
    spread = PRIOR_SPREAD * np.abs(centre)
    n_data = int(rec.train.sum()) * len(CHANNELS)
    corr = correlation_samples(rec.fs)
    prior_weight = np.sqrt(corr / n_data)

    def params_of(theta: np.ndarray) -> Params:
        return modal_to_physical({**start, **dict(zip(free, theta * scales, strict=True))})

    def residual(theta: np.ndarray) -> np.ndarray:
        pull = prior_weight * (theta[held] - centre) / spread
        try:
            out = sim.outputs(params_of(theta))
        except NUMERICAL_ERRORS:
            return np.concatenate([np.full(n_data, 1e3), pull])
        r = (out - rec.measured)[rec.train] / noise.residual_rms[None, :]
        return np.concatenate([r.ravel() / np.sqrt(n_data), pull])

    frozen = None
    if reuse:
        frozen = np.full((n_data + len(held), len(free)), np.nan)
        for i, k in enumerate(free):
            if k in reuse:
                frozen[:n_data, i] = reuse[k] * scales[i]
                frozen[n_data:, i] = 0.0
                if i in held:
                    frozen[n_data + held.index(i), i] = prior_weight / spread[held.index(i)]
    problem = _Problem(residual, frozen)
    fresh = sum(1 for i in range(len(free)) if frozen is None or np.isnan(frozen[0, i]))
    # one BLAS thread for the SVDs of the tall Jacobian, as in `refit.output_error_fit`:
    # threads gain nothing there and contend with the worker processes for the cores
    with threadpool_limits(limits=1, user_api="blas"):
        sol = least_squares(
            problem,
            theta0,
            jac=lambda th: problem.jac(th, lo, hi),
            bounds=(lo, hi),
            max_nfev=max(2, max_runs // (fresh + 1)),
            x_scale=1.0,
            ftol=ftol,
        )
    params = params_of(sol.x)
    J = np.asarray(sol.jac)
    slopes = {k: J[:n_data, i] / scales[i] for i, k in enumerate(free)}
    std: dict[str, float] = {}
    try:
        cov = np.linalg.pinv((J * np.sqrt(n_data)).T @ (J * np.sqrt(n_data)))
        cov *= max(2 * sol.cost, 1e-30) * corr
        std = {k: float(np.sqrt(max(cov[i, i], 0.0)) * scales[i]) for i, k in enumerate(free)}
    except np.linalg.LinAlgError:
        std = {}
    fit = score(rec, noise, sim.outputs(params), effects, params, free, std)
    return replace(fit, slopes=slopes)
