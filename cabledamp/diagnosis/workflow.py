"""The discrepancy workflow: where model and record disagree, which effect is missing, the gap.

Steps (issue 6), each a function of its own:

1. `baseline`: identify the paper's model (Eqs. (1)-(6)) on the training blocks of the record
   (equation-error start, then output-error refinement, `cabledamp.diagnosis.fit`), simulate it
   from the measured currents, cart position and tip force, and compute the gap on the held-out
   blocks: RMS(simulated - measured x_n) / RMS(measured x_n about its mean), both with the
   record's drift below 0.3 Hz removed (as the paper does, Sec. 2.1.2).
2. `cabledamp.diagnosis.locate.locate`: the residual in time, frequency and operating condition.
3. `rank_candidates`: each named effect as a symbolic extension of the model
   value, refit together with the nominal parameters, scored by its held-out gap with a
   penalty per added parameter; `none` unless the best beats the threshold its family earned
   on effect-free records.
4. `diagnose` returns everything the command reports: gap before and after, the extended
   parameter set, fitted effect parameters with standard errors, the ranking.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cabledamp.core.errors import InputError
from cabledamp.core.params import PARAMETER_NAMES, Params
from cabledamp.derivation.effects import EFFECT_KEYS, EFFECT_NAMES
from cabledamp.diagnosis import fit

# Penalty per added parameter on the held-out gap (score = gap * (1 + PENALTY * n_added)).
PENALTY = 0.01
# A candidate is named only when its penalized held-out gap is below (1 - THRESHOLD) times
# the baseline's.  Set from effect-free runs (benchmarks/bench_diagnose.py --calibrate):
# the largest relative improvement any candidate reached on an effect-free record, times a
# safety factor, and larger for families with many members (a delay or a mode frequency is a
# scan over a continuum and fits noise more readily than a fixed-structure term).
THRESHOLD: dict[str, float] = {
    "coulomb_friction": 0.10,
    "cable_slack": 0.10,
    "actuator_lag": 0.10,
    "measurement_delay": 0.15,
    "second_beam_mode": 0.15,
}
FAMILY_MEMBERS: dict[str, str] = {
    "coulomb_friction": "one structure, 2 linear parameters",
    "cable_slack": "one structure, no parameter",
    "actuator_lag": "a time constant per drive",
    "measurement_delay": "a continuum of delays (scan)",
    "second_beam_mode": "a continuum of mode frequencies (scan), 3 parameters",
}

# a candidate whose first refit step lowers the training cost by less than this fraction is
# not refined further (its held-out gap could not beat any threshold above)
EARLY_STOP = 0.02

Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    return None


@dataclass
class CandidateResult:
    """One candidate's refit and score."""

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
    fit: fit.Fit | None = None

    def summary(self) -> dict[str, object]:
        """JSON-ready summary (no arrays)."""
        return {
            "name": self.name,
            "gap": self.gap,
            "score": self.score,
            "improvement": self.improvement,
            "threshold": self.threshold,
            "n_added_parameters": self.n_added,
            "effect_parameters": self.effect_params,
            "std_errors": self.std,
            "nominal_shift_relative": self.nominal_shift,
            "family": FAMILY_MEMBERS.get(self.name, ""),
        }


@dataclass
class Diagnosis:
    """The result of the workflow."""

    missing_effect: str
    gap_before: float
    gap_after: float
    parameters: Params
    baseline: CandidateResult
    ranking: list[CandidateResult]
    data: fit.Data
    start: Params
    channel_gaps: dict[str, dict[str, float]] = field(default_factory=dict)
    location: dict[str, object] = field(default_factory=dict)
    source: str = ""

    @property
    def chosen(self) -> CandidateResult:
        """The named candidate (the baseline when none is named)."""
        for c in self.ranking:
            if c.name == self.missing_effect:
                return c
        return self.baseline

    def as_json(self) -> dict[str, object]:
        """The base keys and the rest of the evidence (non-finite numbers as null)."""
        out = _finite(self._json())
        assert isinstance(out, dict)
        return out

    def _json(self) -> dict[str, object]:
        chosen = self.chosen
        return {
            "missing_effect": self.missing_effect,
            "gap_before": self.gap_before,
            "gap_after": self.gap_after,
            "parameters": self.parameters,
            "effect_parameters": chosen.effect_params,
            "effect_std_errors": chosen.std,
            "nominal_parameters_before": {k: self.baseline.params[k] for k in fit.NOMINAL_FREE},
            "nominal_std_errors_before": {
                k: v for k, v in self.baseline.std.items() if k in fit.NOMINAL_FREE
            },
            "nominal_shift_relative": chosen.nominal_shift,
            "ranking": [c.summary() for c in self.ranking],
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
                "drift_cutoff_hz": fit.DRIFT_CUTOFF_HZ,
            },
        }


def _finite(obj: object) -> object:
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    if isinstance(obj, float | np.floating):
        return float(obj) if np.isfinite(obj) else None
    return obj


# --------------------------------------------------------------------------------------


def held_out_gap(y_sim: np.ndarray, data: fit.Data, channel: int = 0) -> float:
    """RMS(sim - meas) / RMS(meas about its mean) on the held-out samples of one channel."""
    m = data.y[data.test, channel]
    r = y_sim[data.test, channel] - m
    return float(np.sqrt(np.mean(r**2)) / max(np.std(m), 1e-30))


def channel_gaps(y_sim: np.ndarray, data: fit.Data) -> dict[str, float]:
    """The held-out gap of every simulated channel."""
    return {name: held_out_gap(y_sim, data, j) for j, name in enumerate(("x_n", "phi1", "phi2"))}


def check_record(columns: dict[str, np.ndarray], source: str) -> None:
    """Refuse records the workflow cannot use (raises InputError)."""
    t = columns["t"]
    fs = 1.0 / float(t[1] - t[0])
    duration = float(t[-1] - t[0])
    if duration < 8 * 0.5 + fit.BURN_IN_S + 1.0:
        raise InputError(source, "t", "record too short for held-out blocks; record >= 6 s")
    if fs < 200.0:
        raise InputError(source, "t", f"sampling {fs:g} Hz is too slow; record at >= 200 Hz")
    spread = [float(np.std(columns[n])) for n in ("i1", "i2")]
    if max(spread) <= 0.0:
        raise InputError(source, "i1", "neither current varies; excite a drive (a sweep)")
    if float(np.std(columns["x_n"])) <= 0.0:
        raise InputError(source, "x_n", "the tip position is constant; check the channel")


def _nominal_groups() -> tuple[tuple[str, ...], ...]:
    return tuple((k,) for k in fit.NOMINAL_FREE)


def baseline(
    data: fit.Data, start: Params, progress: Progress = _quiet
) -> tuple[CandidateResult, np.ndarray, dict[str, np.ndarray]]:
    """Step 1: the paper's model identified on the training blocks; its held-out gap."""
    progress("baseline: equation-error start (Eqs. 14-23)")
    ee, residuals, _ = fit.equation_error_fit(data, start)
    weights = 1.0 / np.maximum(np.std(data.y[data.train], axis=0), 1e-30)
    progress("baseline: output-error refinement")
    first = fit.output_error_fit((), ee, data, _nominal_groups(), weights, max_iter=1)
    res = data.y[data.train] - first.sim.y[data.train]
    weights = 1.0 / np.maximum(np.sqrt(np.mean(res**2, axis=0)), 1e-30)
    f = fit.output_error_fit((), first.params, data, _nominal_groups(), weights, max_iter=3)
    gap = held_out_gap(f.sim.y, data)
    base = CandidateResult("none", f.params, {}, f.std, gap, gap, 0.0, 0.0, 0, {}, f)
    return base, weights, residuals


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


def excited_band(data: fit.Data) -> tuple[float, float]:
    """Frequency band holding 98 % of the varied current's power above 0.2 Hz."""
    from scipy.signal import welch

    j = 0 if data.excited[0] else 1
    f, p = welch(
        data.u[:, j] - data.u[:, j].mean(),
        fs=data.fs,
        nperseg=int(min(len(data) // 4, 4 * data.fs)),
    )
    keep = f > 0.2
    f, p = f[keep], p[keep]
    c = np.cumsum(p) / np.sum(p)
    lo = float(f[np.searchsorted(c, 0.01)])
    hi = float(f[min(np.searchsorted(c, 0.99), len(f) - 1)])
    return lo, hi


def _effect_groups(name: str, data: fit.Data) -> tuple[tuple[str, ...], ...]:
    if name == "actuator_lag":
        if data.excited[0] and data.excited[1]:
            return (("T_a1",), ("T_a2",))
        return (("T_a1", "T_a2"),)
    if name == "second_beam_mode":
        return tuple((k,) for k in fit.MODAL_KEYS)
    return tuple((k,) for k in EFFECT_KEYS[name] if k != "cable_slack")


def _start_values(
    name: str,
    data: fit.Data,
    base: CandidateResult,
    band: tuple[float, float],
    start: Params,
    weights: np.ndarray,
) -> list[Params]:
    """Starting points of a candidate: the baseline's nominal parameters with the effect's
    starting values, and where the effect's parameters enter linearly, the equation-error
    fit of Eqs. (14)-(23) with the effect's columns (from the parameter file's values)."""
    p = base.params

    def with_(nominal: Params, eff: dict[str, float]) -> Params:
        q = dict(nominal)
        q.update(eff)
        return q

    if name == "coulomb_friction":
        ee = fit.equation_error_system(data, start)
        extra = {
            "drive1": [("tau_c1", ee.cable_terms["sign1"] / p["r_1"])],
            "drive2": [("tau_c2", -ee.cable_terms["sign2"] / p["r_2"])],
        }
        nominal, _, c = fit.equation_error_fit(data, start, extra)
        eff = {k: max(c[k], 1e-4) for k in ("tau_c1", "tau_c2")}
        return [with_(p, eff), with_(nominal, eff)]
    if name == "cable_slack":
        nominal, _, _ = fit.equation_error_fit(data, start, slack=True)
        return [with_(p, {"cable_slack": 1.0}), with_(nominal, {"cable_slack": 1.0})]
    if name == "actuator_lag":
        ee = fit.equation_error_system(data, start)
        extra = {
            "drive1": [("c1", ee.cable_terms["di1"] / p["r_1"])],
            "drive2": [("c2", -ee.cable_terms["di2"] / p["r_2"])],
        }
        nominal, _, c = fit.equation_error_fit(data, start, extra)
        t1 = c["c1"] / nominal["k_t1"] if data.excited[0] else np.nan
        t2 = c["c2"] / nominal["k_t2"] if data.excited[1] else np.nan
        guess = float(np.nanmean([t1, t2]))
        lo = 1.0 / data.fs

        def clip(v: float) -> float:
            return min(max(v, lo), 0.02) if np.isfinite(v) else 2 * lo

        eff = {"T_a1": clip(guess), "T_a2": clip(guess)}
        if data.excited[0] and data.excited[1]:
            eff = {"T_a1": clip(t1), "T_a2": clip(t2)}
        return [with_(p, eff), with_(nominal, eff)]
    if name == "measurement_delay":
        assert base.fit is not None
        tau = phase_slope_delay(data.y[:, 0], base.fit.sim.y[:, 0], data.fs, band)
        return [with_(p, {"tau_d": min(max(tau, 2e-4), 0.03)})]
    if name == "second_beam_mode":
        return [_mode_start(data, p, band, weights)]
    raise ValueError(name)


MODE_SCAN = (1.5, 2.5, 4.0)  # second-mode frequencies tried, x the band's top


def _mode_start(
    data: fit.Data, p: Params, band: tuple[float, float], weights: np.ndarray
) -> Params:
    """The second mode's start: a scan over its frequency; at each member one
    Levenberg-Marquardt step of the modal mass together with the nominal parameters (the mass
    enters nearly linearly); the member with the lowest training cost is kept."""
    groups = _nominal_groups() + (("m_2",),)
    best: tuple[float, Params] | None = None
    for ratio in MODE_SCAN:
        q = dict(p)
        q.update({"m_2": 0.01 * p["m"], "f_2": min(ratio * band[1], 0.4 * data.fs)})
        q["zeta_2"] = 0.05
        f = fit.output_error_fit(("second_beam_mode",), q, data, groups, weights, max_iter=1)
        if np.isfinite(f.cost) and (best is None or f.cost < best[0]):
            best = (f.cost, f.params)
    if best is None:
        q = dict(p)
        q.update({"m_2": 0.01 * p["m"], "f_2": 2.5 * band[1], "zeta_2": 0.05})
        return q
    return best[1]


def refit_candidate(
    name: str,
    data: fit.Data,
    base: CandidateResult,
    weights: np.ndarray,
    band: tuple[float, float],
    start: Params,
    max_iter: int = 8,
) -> CandidateResult:
    """Step 3 for one effect: refit it together with the nominal parameters; score it."""
    groups = _nominal_groups() + _effect_groups(name, data)
    starts = _start_values(name, data, base, band, start, weights)
    best: fit.Fit | None = None
    effects = (name,)
    if len(starts) > 1:
        # several starting points: keep the one the training cost prefers
        scored = []
        for p0 in starts:
            sim = fit.simulate_outputs(effects, p0, data)
            r = fit.weighted_residual(sim.y, data, weights, data.train)
            scored.append((float(r @ r) if np.all(np.isfinite(r)) else np.inf, p0))
        starts = [min(scored, key=lambda z: z[0])[1]]
    for p0 in starts:
        f = fit.output_error_fit(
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
    gap = held_out_gap(best.sim.y, data)
    n_added = len(_effect_groups(name, data))
    score = gap * (1.0 + PENALTY * n_added)
    improvement = 1.0 - score / base.gap if base.gap > 0 else 0.0
    best.params = fit.modal_to_physical(best.params)
    eff = {k: best.params[k] for k in EFFECT_KEYS[name]}
    if name == "second_beam_mode":
        eff.update({k: best.params[k] for k in ("f_2", "zeta_2")})
    shift = {
        k: (best.params[k] - base.params[k]) / base.params[k]
        for k in fit.NOMINAL_FREE
        if base.params[k] != 0
    }
    std = {k: v for k, v in best.std.items() if k in eff}
    return CandidateResult(
        name, best.params, eff, std, gap, score, improvement, THRESHOLD[name], n_added, shift, best
    )


def rank_candidates(
    data: fit.Data,
    base: CandidateResult,
    weights: np.ndarray,
    start: Params,
    progress: Progress = _quiet,
    names: tuple[str, ...] = EFFECT_NAMES,
) -> list[CandidateResult]:
    """Every named effect refit and scored; best (lowest penalized gap) first."""
    band = excited_band(data)
    out = []
    for name in names:
        progress(f"candidate {name}: refit with the nominal parameters")
        out.append(refit_candidate(name, data, base, weights, band, start))
    return sorted(out, key=lambda c: c.score)


def decide(base: CandidateResult, ranking: list[CandidateResult]) -> str:
    """The named effect, or "none" when no candidate beats its family's threshold."""
    passing = [c for c in ranking if c.improvement > c.threshold]
    return passing[0].name if passing else "none"


def extended_parameters(start: Params, chosen: CandidateResult) -> Params:
    """The parameter file of the extended model: base keys, then the effect's keys."""
    out = {k: float(chosen.params[k]) for k in PARAMETER_NAMES}
    for k, v in start.items():
        if k not in out and not any(k in keys for keys in EFFECT_KEYS.values()):
            out[k] = v
    if chosen.name != "none":
        for k in EFFECT_KEYS[chosen.name]:
            out[k] = float(chosen.params[k])
    return out


def diagnose(
    columns: dict[str, np.ndarray],
    start: Params,
    source: str = "<record>",
    progress: Progress = _quiet,
    n_blocks: int = 8,
) -> Diagnosis:
    """The whole workflow on one record; ``start`` gives geometry and beam."""
    check_record(columns, source)
    start = {k: v for k, v in start.items() if not any(k in ks for ks in EFFECT_KEYS.values())}
    progress("preparing the record: filtered derivatives, drift removal, blocks")
    data = fit.prepare(columns, n_blocks=n_blocks)
    base, weights, ee_res = baseline(data, start, progress)
    if not np.isfinite(base.gap):
        raise InputError(
            source,
            "x_n",
            "the paper model identified on this record does not simulate it; check the "
            "units (SI: m, rad, A) and the geometry in the parameter file",
        )
    ranking = rank_candidates(data, base, weights, start, progress)
    name = decide(base, ranking)
    chosen = next((c for c in ranking if c.name == name), base)
    params = extended_parameters(start, chosen)
    gaps = {"none": channel_gaps(base.fit.sim.y, data)} if base.fit else {}
    for c in ranking:
        if c.fit is not None:
            gaps[c.name] = channel_gaps(c.fit.sim.y, data)
    from cabledamp.diagnosis.locate import locate

    progress("locating the residual: time, frequency, operating condition")
    location = locate(data, base, chosen, ee_res, excited_band(data))
    return Diagnosis(
        missing_effect=name,
        gap_before=base.gap,
        gap_after=chosen.gap,
        parameters=params,
        baseline=base,
        ranking=ranking,
        data=data,
        start=start,
        channel_gaps=gaps,
        location=location,
        source=source,
    )
