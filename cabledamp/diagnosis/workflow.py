"""The discrepancy workflow: where model and record disagree, which effects are missing, the gap.

Steps, each a function of its own:

1. `baseline`: identify the paper's model (Eqs. (1)-(6)) on the training blocks of the record
   (equation-error start, then output-error refinement, `cabledamp.diagnosis.refit`), simulate it
   from the measured currents, cart position and tip force, and compute the gap on the held-out
   blocks: RMS(simulated - measured x_n) / RMS(measured x_n about its mean), both with the
   record's drift below 0.3 Hz removed (as the paper does, Sec. 2.1.2).  The baseline gets the
   same fitting effort as every candidate (the same iteration limit, several starting points),
   and it is refit again from every candidate's nominal parameters when those fit it better,
   so that an improvement belongs to the effect and not to a better refit of Eqs. (1)-(6).
2. `cabledamp.diagnosis.locate.locate`: the residual in time, frequency and operating condition.
3. `rank_candidates`: each named effect as a symbolic extension of the current model value,
   refit together with the nominal parameters (and the effects already added), started from the
   data (a delay and a lag scanned over 0-20 ms, a second mode from above the first to 0.4 fs
   and at the residual spectrum's peaks, friction on either drive or both), scored by its
   held-out gap with a penalty per added parameter.  A candidate counts only when it beats the
   threshold its family earned on effect-free records *and* its fitted parameters are
   distinguishable from "absent" (more than two standard errors from zero, a delay or lag of at
   least one sample, a cable that does slacken).  A candidate that fails numerically is
   reported as failed and the run goes on.
4. `diagnose`: forward selection -- the best passing effect is added, the model refit, and the
   remaining effects are tested against their thresholds with it in the model, until none
   passes.  The final gap is compared with the floor the record's own noise leaves
   (`cabledamp.diagnosis.locate.noise_floor`); a rest clearly above it ends the list of missing
   effects with "unexplained", localized by equation, frequency and operating condition.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context

import numpy as np

from cabledamp.core.errors import InputError
from cabledamp.core.params import PARAMETER_NAMES, TERM_KEY, Params
from cabledamp.derivation.effects import EFFECT_KEYS, EFFECT_NAMES
from cabledamp.diagnosis import equation_error, outputs, record, refit
from cabledamp.numerics.signals import delayed

# Penalty per added parameter on the held-out gap (score = gap * (1 + PENALTY * n_added)).
PENALTY = 0.01
# A candidate is named only when its penalized held-out gap is below (1 - THRESHOLD) times
# the current model's.  Set from effect-free runs (benchmarks/bench_diagnose.py --calibrate):
# the largest relative improvement any candidate reached on an effect-free record, times a
# safety factor, and larger for families with many members (a delay or a mode frequency is a
# scan over a continuum and fits noise more readily than a fixed-structure term).
# With the fair baseline no candidate improved an effect-free record by more than +0.001
# (benchmarks/bench_diagnose.py --calibrate, docs/diagnose.md); the thresholds keep a wide
# margin above that, wider for the scanned families.
THRESHOLD: dict[str, float] = {
    "coulomb_friction": 0.06,
    "cable_slack": 0.06,
    "actuator_lag": 0.06,
    "measurement_delay": 0.08,
    "second_beam_mode": 0.08,
}
FAMILY_MEMBERS: dict[str, str] = {
    "coulomb_friction": "one structure, 2 linear parameters (either drive or both)",
    "cable_slack": "one structure, no parameter",
    "actuator_lag": "a time constant per drive (scan 0-20 ms)",
    "measurement_delay": "a continuum of delays (scan 0-20 ms)",
    "second_beam_mode": "a continuum of mode frequencies (scan to 0.4 fs), 3 parameters",
}

MAX_ITER = 8  # Levenberg-Marquardt iterations of every model, the baseline included
MAX_EFFECTS = 3  # forward selection adds at most this many named effects
# a candidate whose first refit step lowers the training cost by less than this fraction is
# not refined further (its held-out gap could not beat any threshold above)
EARLY_STOP = 0.02
SCAN_MS = (0.0, 20.0)  # delays and lags scanned over this range
MIN_SLACK_SAMPLES = 5  # a cable slackens when its computed tension is negative this often

Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    return None


@dataclass
class CandidateResult:
    """One model's refit and score: the baseline, a candidate, or a model of the selection."""

    name: str
    params: Params
    effect_params: dict[str, float]
    std: dict[str, float]
    gap: float
    score: float
    improvement: float
    threshold: float
    n_added: int
    nominal_shift: dict[str, float]
    fit: refit.Fit | None = None
    effects: tuple[str, ...] = ()
    status: str = "ok"  # "ok", "failed" (numerically) or "absent" (parameters ~ zero)
    note: str = ""
    own: tuple[str, ...] = ()  # the candidate's own effect keys (its ranking line)

    def own_params(self) -> tuple[dict[str, float], dict[str, float]]:
        """The candidate's own effect parameters and their standard errors."""
        keys = self.own or tuple(self.effect_params)
        vals = {k: v for k, v in self.effect_params.items() if k in keys}
        return vals, {k: v for k, v in self.std.items() if k in vals}

    @property
    def passes(self) -> bool:
        """Beats its family's threshold with parameters distinguishable from absent."""
        return self.status == "ok" and bool(self.improvement > self.threshold)

    def summary(self) -> dict[str, object]:
        """JSON-ready summary (no arrays)."""
        return {
            "name": self.name,
            "status": self.status,
            "note": self.note,
            "gap": self.gap,
            "score": self.score,
            "improvement": self.improvement,
            "threshold": self.threshold,
            "passes": self.passes,
            "n_added_parameters": self.n_added,
            "effect_parameters": self.own_params()[0],
            "std_errors": self.own_params()[1],
            "nominal_shift_relative": self.nominal_shift,
            "family": FAMILY_MEMBERS.get(self.name, ""),
        }


@dataclass
class Step:
    """One round of the forward selection: the model it started from and its ranking."""

    effects: tuple[str, ...]
    gap: float
    ranking: list[CandidateResult]
    added: str | None


@dataclass
class Diagnosis:
    """The result of the workflow."""

    missing_effects: list[str]
    gap_before: float
    gap_after: float
    parameters: Params
    baseline: CandidateResult
    final: CandidateResult
    steps: list[Step]
    data: record.Data
    start: Params
    channel_gaps: dict[str, dict[str, float]] = field(default_factory=dict)
    location: dict[str, object] = field(default_factory=dict)
    noise: dict[str, object] = field(default_factory=dict)
    rest: dict[str, object] = field(default_factory=dict)
    discovered: list[dict[str, object]] = field(default_factory=list)
    unexplained_gap: float = float("nan")  # the named effects' gap, before discovered terms
    source: str = ""

    @property
    def missing_effect(self) -> str:
        """The first missing effect, or "none"."""
        return self.missing_effects[0] if self.missing_effects else "none"

    @property
    def named(self) -> list[str]:
        """The named effects added to the model (without "unexplained")."""
        return [e for e in self.missing_effects if e != "unexplained"]

    @property
    def ranking(self) -> list[CandidateResult]:
        """The first round's ranking (every candidate against the paper model)."""
        return self.steps[0].ranking if self.steps else []

    @property
    def chosen(self) -> CandidateResult:
        """The final model (the baseline when no effect is named)."""
        return self.final

    def gap_sequence(self) -> list[dict[str, object]]:
        """Gap before, after each addition, and of the final model."""
        out: list[dict[str, object]] = [{"model": "paper model", "gap": self.gap_before}]
        effects: list[str] = []
        for k, st in enumerate(self.steps):
            if st.added is None:
                continue
            effects.append(st.added)
            # the model with the addition, as refit fairly in the next round (or the final)
            gap = self.steps[k + 1].gap if k + 1 < len(self.steps) else self.final.gap
            out.append({"model": "+ " + " + ".join(effects), "added": st.added, "gap": gap})
        out.append({"model": "final", "gap": self.gap_after})
        return out

    def as_json(self) -> dict[str, object]:
        """The base keys and the rest of the evidence (non-finite numbers as null)."""
        out = _finite(self._json())
        assert isinstance(out, dict)
        return out

    def _json(self) -> dict[str, object]:
        final = self.final
        return {
            "missing_effect": self.missing_effect,
            "missing_effects": list(self.missing_effects),
            "gap_before": self.gap_before,
            "gap_after": self.gap_after,
            "gaps": self.gap_sequence(),
            "parameters": self.parameters,
            "effect_parameters": final.effect_params,
            "effect_std_errors": {k: v for k, v in final.std.items() if k in final.effect_params},
            "nominal_parameters_before": {k: self.baseline.params[k] for k in refit.NOMINAL_FREE},
            "nominal_std_errors_before": {
                k: v for k, v in self.baseline.std.items() if k in refit.NOMINAL_FREE
            },
            "nominal_shift_relative": _shift(self.baseline, final),
            "ranking": [c.summary() for c in self.ranking],
            "selection": [
                {
                    "model_effects": list(st.effects),
                    "model_gap": st.gap,
                    "added": st.added,
                    "ranking": [c.summary() for c in st.ranking],
                }
                for st in self.steps
            ],
            "noise_floor": self.noise,
            "unexplained_rest": self.rest,
            "discovered_terms": [
                {k: v for k, v in t.items() if k != "fit"} for t in self.discovered
            ],
            "channel_gaps": self.channel_gaps,
            "location": self.location,
            "split": {
                "blocks": [
                    {
                        "start_s": float(self.data.t[a]),
                        "stop_s": float(self.data.t[b - 1]),
                        "use": k,
                    }
                    for a, b, k in self.data.blocks
                ],
                "drift_cutoff_hz": record.DRIFT_CUTOFF_HZ,
            },
        }


def _finite(obj: object) -> object:
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    if isinstance(obj, float | np.floating):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def _shift(base: CandidateResult, other: CandidateResult) -> dict[str, float]:
    return {
        k: (other.params[k] - base.params[k]) / base.params[k]
        for k in refit.NOMINAL_FREE
        if base.params[k] != 0
    }


# --------------------------------------------------------------------------------------


def held_out_gap(y_sim: np.ndarray, data: record.Data, channel: int = 0) -> float:
    """RMS(sim - meas) / RMS(meas about its mean) on the held-out samples of one channel."""
    m = data.y[data.test, channel]
    r = y_sim[data.test, channel] - m
    return float(np.sqrt(np.mean(r**2)) / max(np.std(m), 1e-30))


def channel_gaps(y_sim: np.ndarray, data: record.Data) -> dict[str, float]:
    """The held-out gap of every simulated channel."""
    return {name: held_out_gap(y_sim, data, j) for j, name in enumerate(("x_n", "phi1", "phi2"))}


def check_record(columns: dict[str, np.ndarray], source: str) -> None:
    """Refuse records the workflow cannot use (raises InputError)."""
    t = columns["t"]
    fs = 1.0 / float(t[1] - t[0])
    duration = float(t[-1] - t[0])
    if duration < 8 * 0.5 + record.BURN_IN_S + 1.0:
        raise InputError(source, "t", "record too short for held-out blocks; record >= 6 s")
    if fs < 200.0:
        raise InputError(source, "t", f"sampling {fs:g} Hz is too slow; record at >= 200 Hz")
    spread = [float(np.std(columns[n])) for n in ("i1", "i2")]
    if max(spread) <= 0.0:
        raise InputError(source, "i1", "neither current varies; excite a drive (a sweep)")
    if float(np.std(columns["x_n"])) <= 0.0:
        raise InputError(source, "x_n", "the tip position is constant; check the channel")


def _nominal_groups() -> tuple[tuple[str, ...], ...]:
    return tuple((k,) for k in refit.NOMINAL_FREE)


def _model_groups(effects: tuple[str, ...], data: record.Data) -> tuple[tuple[str, ...], ...]:
    groups = _nominal_groups()
    for e in effects:
        groups += _effect_groups(e, data)
    return groups


def _cost(effects: tuple[str, ...], p: Params, data: record.Data, weights: np.ndarray) -> float:
    """Weighted training cost of a model at a parameter set (inf when it does not simulate)."""
    try:
        sim = outputs.simulate_outputs(effects, p, data)
    except (RuntimeError, ValueError, FloatingPointError, np.linalg.LinAlgError):
        return float("inf")
    r = outputs.weighted_residual(sim.y, data, weights, data.train)
    return float(r @ r) if np.all(np.isfinite(r)) else float("inf")


def _best_of(
    effects: tuple[str, ...], starts: list[Params], data: record.Data, weights: np.ndarray
) -> Params:
    """The starting point with the lowest training cost."""
    scored = [(_cost(effects, p0, data, weights), j) for j, p0 in enumerate(starts)]
    return starts[min(scored)[1]]


def _model_result(
    name: str,
    effects: tuple[str, ...],
    f: refit.Fit,
    data: record.Data,
    reference: CandidateResult | None,
    n_added: int,
) -> CandidateResult:
    gap = held_out_gap(f.sim.y, data)
    score = gap * (1.0 + PENALTY * n_added)
    improvement = 0.0
    if reference is not None:
        improvement = 1.0 - score / reference.gap if reference.gap > 0 else 0.0
    f.params = outputs.modal_to_physical(f.params)
    eff: dict[str, float] = {}
    for e in effects:
        eff.update({k: f.params[k] for k in EFFECT_KEYS.get(e, (e,))})
        if e == "second_beam_mode":
            eff.update({k: f.params[k] for k in ("f_2", "zeta_2")})
    std = {k: v for k, v in f.std.items() if k in eff or k in refit.NOMINAL_FREE}
    shift = {}
    if reference is not None:
        shift = {
            k: (f.params[k] - reference.params[k]) / reference.params[k]
            for k in refit.NOMINAL_FREE
            if reference.params[k] != 0
        }
    return CandidateResult(
        name,
        f.params,
        eff,
        std,
        gap,
        score,
        improvement,
        THRESHOLD.get(name, 0.0),
        n_added,
        shift,
        f,
        effects,
    )


def fit_model(
    effects: tuple[str, ...],
    starts: list[Params],
    data: record.Data,
    weights: np.ndarray,
    max_iter: int = MAX_ITER,
) -> refit.Fit:
    """Output-error fit of a model (nominal and effect parameters) from its best start."""
    p0 = _best_of(effects, starts, data, weights) if len(starts) > 1 else starts[0]
    return refit.output_error_fit(
        effects, p0, data, _model_groups(effects, data), weights, max_iter=max_iter
    )


def baseline(
    data: record.Data, start: Params, progress: Progress = _quiet
) -> tuple[CandidateResult, np.ndarray, dict[str, np.ndarray]]:
    """Step 1: the paper's model identified on the training blocks; its held-out gap.

    The same effort as a candidate: starts from the equation-error fit of Eqs. (14)-(23) and
    from the parameter file's values, the better one refined with `MAX_ITER` iterations."""
    progress("baseline: equation-error start (Eqs. 14-23)")
    ee, residuals, _ = equation_error.equation_error_fit(data, start)
    weights = 1.0 / np.maximum(np.std(data.y[data.train], axis=0), 1e-30)
    progress("baseline: output-error refinement")
    first = refit.output_error_fit((), ee, data, _nominal_groups(), weights, max_iter=1)
    res = data.y[data.train] - first.sim.y[data.train]
    weights = 1.0 / np.maximum(np.sqrt(np.mean(res**2, axis=0)), 1e-30)
    f = fit_model((), [first.params, dict(start)], data, weights)
    base = _model_result("none", (), f, data, None, 0)
    return base, weights, residuals


def _refit_from(
    current: CandidateResult, nominal: Params, data: record.Data, weights: np.ndarray
) -> CandidateResult | None:
    """The current model refit from another nominal parameter set, when that fits it better."""
    q = dict(current.params)
    q.update({k: nominal[k] for k in refit.NOMINAL_FREE})
    assert current.fit is not None
    if not _cost(current.effects, q, data, weights) < current.fit.cost * (1 - 1e-6):
        return None
    f = fit_model(current.effects, [q], data, weights)
    if not f.cost < current.fit.cost:
        return None
    return _model_result(current.name, current.effects, f, data, None, 0)


def phase_slope_delay(
    y_meas: np.ndarray, y_sim: np.ndarray, fs: float, band: tuple[float, float]
) -> float:
    """Delay of measured against simulated x_n from the slope of the cross-spectrum phase."""
    from scipy.signal import csd, welch

    nper = int(min(len(y_meas) // 4, 4 * fs))
    f, pxy = csd(y_sim, y_meas, fs=fs, nperseg=nper)
    _, pxx = welch(y_sim, fs=fs, nperseg=nper)
    sel = (f >= band[0]) & (f <= band[1]) & (pxx > 1e-6 * pxx.max())
    if sel.sum() < 3:
        return 0.0
    phase = np.unwrap(np.angle(pxy[sel]))
    w = np.abs(pxy[sel])
    om = 2 * np.pi * f[sel]
    tau = -float(np.sum(w * om * phase) / np.sum(w * om * om))
    return tau


def excited_band(data: record.Data) -> tuple[float, float]:
    """Frequency band holding 98 % of the varied currents' power above 0.2 Hz."""
    from scipy.signal import welch

    f, p = welch(
        data.u - data.u.mean(axis=0),
        fs=data.fs,
        nperseg=int(min(len(data) // 4, 4 * data.fs)),
        axis=0,
    )
    p = p.sum(axis=1)
    keep = f > 0.2
    f, p = f[keep], p[keep]
    c = np.cumsum(p) / np.sum(p)
    lo = float(f[np.searchsorted(c, 0.01)])
    hi = float(f[min(np.searchsorted(c, 0.99), len(f) - 1)])
    return lo, hi


def _effect_groups(name: str, data: record.Data) -> tuple[tuple[str, ...], ...]:
    if name == "actuator_lag":
        if data.excited[0] and data.excited[1]:
            return (("T_a1",), ("T_a2",))
        return (("T_a1", "T_a2"),)
    if name == "second_beam_mode":
        # the beam's m of Eq. (10) assumes one mode; with a second one the tip's mass is
        # refit, the static stiffness k (Eq. (11)) and the damping b stay
        return tuple((k,) for k in outputs.MODAL_KEYS) + (("m",),)
    return tuple((k,) for k in EFFECT_KEYS[name] if k != "cable_slack")


def _start_values(
    name: str,
    data: record.Data,
    base: CandidateResult,
    band: tuple[float, float],
    start: Params,
    weights: np.ndarray,
) -> list[Params]:
    """Starting points of a candidate, from the data: the current model's parameters with
    the effect's parameters from a scan over its physical range and, where the effect's
    parameters enter linearly, the equation-error fit of Eqs. (14)-(23) with the effect's
    columns."""
    p = base.params
    effects = tuple(base.effects) + (name,)

    def with_(nominal: Params, eff: dict[str, float]) -> Params:
        q = dict(p)
        q.update({k: nominal[k] for k in refit.NOMINAL_FREE})
        q.update(eff)
        return q

    if name == "coulomb_friction":
        ee = equation_error.equation_error_system(data, start)
        extra = {
            "drive1": [("tau_c1", ee.cable_terms["sign1"] / p["r_1"])],
            "drive2": [("tau_c2", -ee.cable_terms["sign2"] / p["r_2"])],
        }
        nominal, _, c = equation_error.equation_error_fit(data, start, extra)
        t1, t2 = (max(c[k], 1e-4) for k in ("tau_c1", "tau_c2"))
        eff = {"tau_c1": t1, "tau_c2": t2}
        one = [{"tau_c1": t1, "tau_c2": 0.0}, {"tau_c1": 0.0, "tau_c2": t2}]
        scan = [{"tau_c1": 0.02, "tau_c2": 0.02}]
        scan += [{"tau_c1": 0.02, "tau_c2": 0.0}, {"tau_c1": 0.0, "tau_c2": 0.02}]
        cands = [with_(p, eff), with_(nominal, eff)] + [with_(p, e) for e in one + scan]
        return [_best_of(effects, cands, data, weights)]
    if name == "cable_slack":
        nominal, _, _ = equation_error.equation_error_fit(data, start, slack=True)
        cands = [with_(p, {"cable_slack": 1.0}), with_(nominal, {"cable_slack": 1.0})]
        return [_best_of(effects, cands, data, weights)]
    if name == "actuator_lag":
        ee = equation_error.equation_error_system(data, start)
        extra = {
            "drive1": [("c1", ee.cable_terms["di1"] / p["r_1"])],
            "drive2": [("c2", -ee.cable_terms["di2"] / p["r_2"])],
        }
        nominal, _, c = equation_error.equation_error_fit(data, start, extra)
        lo, hi = 1.0 / data.fs, SCAN_MS[1] * 1e-3
        t1 = c["c1"] / nominal["k_t1"] if data.excited[0] else np.nan
        t2 = c["c2"] / nominal["k_t2"] if data.excited[1] else np.nan

        def clip(v: float) -> float:
            return min(max(v, lo), hi) if np.isfinite(v) else 2 * lo

        guess = clip(float(np.nanmean([t1, t2])))
        cands = [with_(p, {"T_a1": guess, "T_a2": guess})]
        cands.append(with_(nominal, {"T_a1": guess, "T_a2": guess}))
        if data.excited[0] and data.excited[1]:
            cands.append(with_(p, {"T_a1": clip(t1), "T_a2": clip(t2)}))
        for v in np.geomspace(lo, hi, 5):
            cands.append(with_(p, {"T_a1": float(v), "T_a2": float(v)}))
        return [_best_of(effects, cands, data, weights)]
    if name == "measurement_delay":
        return [with_(p, {"tau_d": _delay_scan(data, base, band, weights)})]
    if name == "second_beam_mode":
        return [_mode_start(data, base, band, weights, start)]
    raise ValueError(name)


def _delay_scan(
    data: record.Data, base: CandidateResult, band: tuple[float, float], weights: np.ndarray
) -> float:
    """The delay of the recorded x_n with the lowest training cost on a 0.25 ms grid over
    0-20 ms (and the cross-spectrum's phase slope): a delay only shifts the current model's
    simulated x_n, so the scan needs no further simulation."""
    assert base.fit is not None
    xn = base.fit.sim.states[:, 0]
    mask = data.train
    grid = list(np.arange(SCAN_MS[0], SCAN_MS[1] + 1e-9, 0.25) * 1e-3)
    tau = phase_slope_delay(data.y[:, 0], base.fit.sim.y[:, 0], data.fs, band)
    if np.isfinite(tau) and 0 < tau < SCAN_MS[1] * 1e-3:
        grid.append(tau)
    best = (np.inf, 2e-4)
    for v in grid:
        y = record.remove_drift(delayed(xn, v, data.fs), data.fs)
        r = (data.y[mask, 0] - y[mask]) * weights[0]
        c = float(r @ r)
        if c < best[0]:
            best = (c, float(v))
    return max(best[1], 2e-4)


def mode_frequencies(
    data: record.Data, base: CandidateResult, start: Params, n_grid: int = 7
) -> list[float]:
    """Second-mode frequencies to try: a log grid from above the first mode to 0.4 fs and
    the peaks of the current model's x_n residual spectrum (absolute, and relative to the
    measured spectrum) in that range -- inside or above the excited band."""
    from scipy.signal import welch

    assert base.fit is not None
    lo, hi = refit.bounds("f_2", start, data.fs)
    grid = list(np.geomspace(1.05 * lo, 0.95 * hi, n_grid))
    res = data.y[:, 0] - base.fit.sim.y[:, 0]
    nper = int(min(len(data) // 4, 2 * data.fs))
    f, p_res = welch(res, fs=data.fs, nperseg=nper)
    _, p_meas = welch(data.y[:, 0], fs=data.fs, nperseg=nper)
    sel = (f > 1.05 * lo) & (f < 0.95 * hi)
    peaks: list[float] = []
    for spec in (p_res, p_res / np.maximum(p_meas, 1e-300)):
        s = np.convolve(spec, np.ones(3) / 3, mode="same")
        idx = np.nonzero(sel)[0]
        order = idx[np.argsort(s[idx])[::-1]]
        taken = 0
        for k in order:
            fk = float(f[k])
            if all(abs(fk - q) > 0.08 * q for q in peaks):
                peaks.append(fk)
                taken += 1
            if taken == 2:
                break
    out = peaks + [g for g in grid if all(abs(g - q) > 0.1 * q for q in peaks)]
    return out


def coupled_mode_start(p: Params, f_seen: float, share: float, zeta: float = 0.03) -> Params:
    """The coupled-mass form of a second mode seen at ``f_seen`` that takes the fraction
    ``share`` of the beam's static compliance, with the first mode and the static stiffness
    of the parameter file (Eqs. (10), (11)) kept.

    The two modes as a sum (modal superposition: k_1 = k/(1-share), k_2 = k/share, both
    modal masses from their frequencies) and the coupled-mass chain are two realizations of one
    compliance; the chain's tip mass is the high-frequency mass 1/(1/m_1 + 1/m_2), its internal
    frequency the antiresonance, its coupling stiffness from the sum of the squared poles.
    """
    k = p["k"]
    w1 = np.sqrt(p["k"] / p["m"])
    w2 = 2 * np.pi * f_seen
    k1, k2 = k / (1.0 - share), k / share
    m1, m2 = k1 / w1**2, k2 / w2**2
    m = m1 * m2 / (m1 + m2)
    wz2 = (k1 + k2) / (m1 + m2)
    kc = max(m * (w1**2 + w2**2 - wz2) - k, 1e-6 * k)
    return {
        "m": float(m),
        "m_2": float(kc / wz2),
        "f_2": float(np.sqrt(wz2) / (2 * np.pi)),
        "zeta_2": zeta,
    }


MODE_SHARES = (0.03, 0.1, 0.25)  # fractions of the static compliance a second mode may take


def _mode_start(
    data: record.Data,
    base: CandidateResult,
    band: tuple[float, float],
    weights: np.ndarray,
    start: Params,
) -> Params:
    """The second mode's start: a scan over the frequency at which it is seen
    (`mode_frequencies`) and the share of the static compliance it takes (`MODE_SHARES`),
    each member realized by `coupled_mode_start` on the current model's parameters and
    simulated once; the member of lowest training cost is kept."""
    p = base.params
    effects = tuple(base.effects) + ("second_beam_mode",)
    cands = []
    for f_seen in mode_frequencies(data, base, start):
        for share in MODE_SHARES:
            q = dict(p)
            q.update(coupled_mode_start(p, float(f_seen), share))
            cands.append(q)
    if not cands:
        q = dict(p)
        q.update(coupled_mode_start(p, 2.5 * band[1], MODE_SHARES[0]))
        return q
    return _best_of(effects, cands, data, weights)


def absent_reason(c: CandidateResult, data: record.Data) -> str:
    """Why a refit effect is indistinguishable from absent ("" when it is not): parameters
    within two standard errors of zero, a delay or lag below one sample, a cable that never
    slackens in the fitted model."""
    p, sd = c.effect_params, c.std
    sample = 1.0 / data.fs

    def significant(k: str) -> bool:
        e = sd.get(k, np.nan)
        return bool(np.isfinite(e) and p[k] > 2.0 * e)

    if c.name == "coulomb_friction":
        if not any(significant(k) for k in ("tau_c1", "tau_c2")):
            return "both friction torques within two standard errors of zero"
    elif c.name == "actuator_lag":
        keys = [f"T_a{i + 1}" for i in (0, 1) if data.excited[i]] or ["T_a1", "T_a2"]
        if all(p[k] < sample for k in keys):
            return "current-loop lag below one sample"
        if not any(significant(k) for k in keys):
            return "lag within two standard errors of zero"
    elif c.name == "measurement_delay":
        if p["tau_d"] < sample:
            return "delay below one sample"
        if not significant("tau_d"):
            return "delay within two standard errors of zero"
    elif c.name == "second_beam_mode":
        if not significant("m_2"):
            return "modal mass within two standard errors of zero"
    elif c.name == "cable_slack":
        from cabledamp.numerics.simulate import Trajectory, cable_forces

        assert c.fit is not None
        sim = c.fit.sim
        traj = Trajectory(data.t, sim.states[:, :6], sim.names[:6])
        forces = cable_forces({k: c.params[k] for k in PARAMETER_NAMES}, traj)
        if int(np.sum(np.any(forces < 0.0, axis=1))) < MIN_SLACK_SAMPLES:
            return "no cable slackens in the fitted model"
    return ""


def refit_candidate(
    name: str,
    data: record.Data,
    base: CandidateResult,
    weights: np.ndarray,
    band: tuple[float, float],
    start: Params,
    max_iter: int = MAX_ITER,
) -> CandidateResult:
    """Step 3 for one effect: refit it with the current model's parameters; score it."""
    effects = tuple(e for e in EFFECT_NAMES if e in base.effects or e == name)
    groups = _model_groups(effects, data)
    starts = _start_values(name, data, base, band, start, weights)
    best: refit.Fit | None = None
    for p0 in starts:
        f = refit.output_error_fit(
            effects,
            p0,
            data,
            groups,
            weights,
            max_iter=max_iter,
            early_stop=EARLY_STOP,
            reference=base.fit.cost if base.fit is not None else None,
        )
        if best is None or f.cost < best.cost:
            best = f
    assert best is not None
    if not np.isfinite(best.cost):
        raise FloatingPointError("the refit model does not simulate the record")
    out = _model_result(name, effects, best, data, base, len(_effect_groups(name, data)))
    # the candidate's own parameters only, for its ranking line
    own = set(EFFECT_KEYS[name]) | ({"f_2", "zeta_2"} if name == "second_beam_mode" else set())
    out.own = tuple(k for k in out.effect_params if k in own)
    if not np.isfinite(out.gap):
        raise FloatingPointError("non-finite held-out gap")
    reason = absent_reason(out, data)
    if reason:
        out.status, out.note = "absent", reason
    return out


def failed_candidate(name: str, base: CandidateResult, err: BaseException) -> CandidateResult:
    """The ranking line of a candidate whose refit failed numerically."""
    nan = float("nan")
    return CandidateResult(
        name,
        dict(base.params),
        {},
        {},
        nan,
        nan,
        nan,
        THRESHOLD.get(name, 0.0),
        0,
        {},
        None,
        base.effects,
        "failed",
        f"{type(err).__name__}: {err}".strip()[:200],
    )


def _refit_safe(args: tuple) -> CandidateResult:
    name, data, base, weights, band, start = args
    try:
        return refit_candidate(name, data, base, weights, band, start)
    except Exception as err:  # noqa: BLE001 - a failing candidate is reported, the run goes on
        return failed_candidate(name, base, err)


def _workers() -> int:
    env = os.environ.get("CABLEDAMP_WORKERS", "")
    if env.isdigit() and int(env) > 0:
        return int(env)
    return min(2, os.cpu_count() or 1)


def _sort_key(c: CandidateResult) -> tuple[int, float]:
    rank = {"ok": 0, "absent": 1, "failed": 2}[c.status]
    return (0 if c.passes else 1 + rank, c.score if np.isfinite(c.score) else np.inf)


def rank_candidates(
    data: record.Data,
    base: CandidateResult,
    weights: np.ndarray,
    start: Params,
    progress: Progress = _quiet,
    names: tuple[str, ...] = EFFECT_NAMES,
    pool: ProcessPoolExecutor | None = None,
) -> list[CandidateResult]:
    """Every effect not yet in the model refit and scored; passing ones first, then by
    penalized gap.  With a pool, candidates are refit in parallel processes."""
    band = excited_band(data)
    tasks = [(name, data, base, weights, band, start) for name in names]
    out: list[CandidateResult] = []
    if pool is not None and len(tasks) > 1:
        futures = [pool.submit(_refit_safe, t) for t in tasks]
        for name, fut in zip(names, futures, strict=True):
            try:
                c = fut.result()
            except Exception as err:  # noqa: BLE001 - a lost worker fails its candidate only
                c = failed_candidate(name, base, err)
            progress(_line(c))
            out.append(c)
    else:
        for t in tasks:
            progress(f"candidate {t[0]}: refit with the nominal parameters")
            c = _refit_safe(t)
            progress(_line(c))
            out.append(c)
    return sorted(out, key=_sort_key)


def _line(c: CandidateResult) -> str:
    if c.status == "failed":
        return f"result: candidate {c.name:<18} failed ({c.note})"
    tail = "passes" if c.passes else (c.note or "below threshold")
    return (
        f"result: candidate {c.name:<18} gap {c.gap:.4f} improvement {c.improvement:+.3f} "
        f"(threshold {c.threshold:.2f}): {tail}"
    )


def _polish(
    current: CandidateResult,
    ranking: list[CandidateResult],
    data: record.Data,
    weights: np.ndarray,
) -> tuple[CandidateResult, list[CandidateResult]]:
    """Fair comparison: the current model refit from each candidate's nominal parameters
    when they fit it better; the candidates' improvements against the improved model."""
    for c in ranking:
        if c.status == "failed":
            continue
        better = _refit_from(current, c.params, data, weights)
        if better is not None:
            better.improvement, better.threshold = current.improvement, current.threshold
            better.n_added, better.nominal_shift = current.n_added, current.nominal_shift
            better.name = current.name
            current = better
    for c in ranking:
        if c.status != "failed" and current.gap > 0:
            c.improvement = 1.0 - c.score / current.gap
    return current, sorted(ranking, key=_sort_key)


def extended_parameters(start: Params, final: CandidateResult) -> Params:
    """The parameter file of the extended model: base keys, then the effects' keys."""
    out = {k: float(final.params[k]) for k in PARAMETER_NAMES}
    for k, v in start.items():
        if k not in out and not any(k in keys for keys in EFFECT_KEYS.values()):
            out[k] = v
    for e in EFFECT_NAMES:
        if e in final.effects:
            for k in EFFECT_KEYS[e]:
                out[k] = float(final.params[k])
    for e in final.effects:
        if TERM_KEY.match(e):
            out[e] = float(final.params[e])
    return out


def select_effects(
    data: record.Data,
    base: CandidateResult,
    weights: np.ndarray,
    start: Params,
    progress: Progress = _quiet,
    pool: ProcessPoolExecutor | None = None,
) -> tuple[CandidateResult, CandidateResult, list[Step]]:
    """Forward selection: add the best passing effect, refit, test the rest with it in the
    model; stop when none passes.  Returns the (fairly refit) baseline, the final model and
    the rounds."""
    current = base
    steps: list[Step] = []
    first = True
    while len(current.effects) < MAX_EFFECTS:
        names = tuple(e for e in EFFECT_NAMES if e not in current.effects)
        label = " + ".join(current.effects) or "paper model"
        progress(f"selection round {len(steps) + 1}: candidates against {label}")
        ranking = rank_candidates(data, current, weights, start, progress, names, pool)
        current, ranking = _polish(current, ranking, data, weights)
        if first:
            base, first = current, False
        passing = [c for c in ranking if c.passes]
        added = passing[0].name if passing else None
        steps.append(Step(tuple(current.effects), current.gap, ranking, added))
        if added is None:
            break
        current = next(c for c in ranking if c.name == added)
    return base, current, steps


def diagnose(
    columns: dict[str, np.ndarray],
    start: Params,
    source: str = "<record>",
    progress: Progress = _quiet,
    n_blocks: int = 8,
    workers: int | None = None,
) -> Diagnosis:
    """The whole workflow on one record; ``start`` gives geometry and beam."""
    from cabledamp.diagnosis.locate import locate, noise_floor, unexplained_rest

    check_record(columns, source)
    start = {k: v for k, v in start.items() if not any(k in ks for ks in EFFECT_KEYS.values())}
    progress("preparing the record: filtered derivatives, drift removal, blocks")
    data = record.prepare(columns, n_blocks=n_blocks)
    try:
        base, weights, ee_res = baseline(data, start, progress)
    except (RuntimeError, ValueError, FloatingPointError, np.linalg.LinAlgError) as err:
        raise InputError(
            source, "x_n", f"the paper model cannot be fitted to this record ({err})"
        ) from err
    if not np.isfinite(base.gap):
        raise InputError(
            source,
            "x_n",
            "the paper model identified on this record does not simulate it; check the "
            "units (SI: m, rad, A) and the geometry in the parameter file",
        )
    n_workers = _workers() if workers is None else workers
    pool = None
    if n_workers > 1:
        pool = ProcessPoolExecutor(max_workers=n_workers, mp_context=get_context("fork"))
    try:
        base, final, steps = select_effects(data, base, weights, start, progress, pool)
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    missing = [st.added for st in steps if st.added is not None]
    params = extended_parameters(start, final)
    gaps = {"none": channel_gaps(base.fit.sim.y, data)} if base.fit else {}
    for st in steps:
        for c in st.ranking:
            if c.fit is not None and c.name not in gaps:
                gaps[c.name] = channel_gaps(c.fit.sim.y, data)
    if final.fit is not None:
        gaps["final"] = channel_gaps(final.fit.sim.y, data)
    progress("locating the residual: time, frequency, operating condition")
    band = excited_band(data)
    location = locate(data, base, final, ee_res, band)
    noise = noise_floor(data, final, band)
    rest: dict[str, object] = {}
    discovered: list[dict[str, object]] = []
    named_gap = final.gap
    if final.gap > float(noise["unexplained_above"]):  # type: ignore[arg-type]
        missing.append("unexplained")
        rest = unexplained_rest(data, final, band, noise)
        progress("beyond the list: sparse regression of the equation residuals on a library")
        discovered, final = _discover(data, final, weights)
        params = extended_parameters(start, final)
        if final.fit is not None:
            gaps["final"] = channel_gaps(final.fit.sim.y, data)
    return Diagnosis(
        missing_effects=missing,
        gap_before=base.gap,
        gap_after=final.gap,
        parameters=params,
        baseline=base,
        final=final,
        steps=steps,
        data=data,
        start=start,
        channel_gaps=gaps,
        location=location,
        noise=noise,
        rest=rest,
        discovered=discovered,
        unexplained_gap=named_gap,
        source=source,
    )


def _discover(
    data: record.Data, final: CandidateResult, weights: np.ndarray
) -> tuple[list[dict[str, object]], CandidateResult]:
    """Discovered terms that pass the held-out test; the final model with the best equation
    term added (the model the parameter file describes)."""
    from cabledamp.diagnosis.discover import discover

    try:
        terms = discover(data, final, weights)
    except Exception as err:  # noqa: BLE001 - the search is optional, the diagnosis stands
        return [{"equation": "", "expression": "", "failed": f"{type(err).__name__}: {err}"}], final
    for t in terms:
        f = t.get("fit")
        if t["in_parameter_file"] and isinstance(f, refit.Fit):
            keys = tuple(sorted(t["coefficients"]))  # type: ignore[arg-type]
            model = _model_result("discovered_terms", f.effects, f, data, final, len(keys))
            model.effects = tuple(final.effects) + keys
            return terms, model
    return terms, final
