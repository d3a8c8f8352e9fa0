"""Starting points of each candidate effect, from the data (not from a simulator's habits).

Each effect's record names its strategy (`cabledamp.derivation.effects.FitSpec.start`):
columns of the effect added to the equation-error fit of Eqs. (14)-(23) where its parameters
enter linearly (dry friction, the slack cables' active set, a current lag), and scans over the
effect's physical range (delays and lags over 0-20 ms, a second mode from above the first to
0.4 fs and at the residual spectrum's peaks, in shares of the static compliance; any effect's
own values, `value_scan`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cabledamp.core.params import Params
from cabledamp.derivation.effects import FIT
from cabledamp.diagnosis import equation_error, record, refit
from cabledamp.diagnosis.result import CandidateResult
from cabledamp.diagnosis.scores import best_start, ranked_starts
from cabledamp.numerics.signals import delayed

SCAN_MS = (0.0, 20.0)  # delays and lags scanned over this range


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


@dataclass(frozen=True)
class StartContext:
    """What a start strategy sees: the record, the current model, the excited band, the
    parameter file's values, the fit's channel weights and the base parameters refit with the
    effect (`FitSpec.also_free`, or none)."""

    name: str
    data: record.Data
    base: CandidateResult
    band: tuple[float, float]
    start: Params
    weights: np.ndarray
    free: tuple[str, ...] = ()

    @property
    def effects(self) -> tuple[str, ...]:
        """The current model's effects and the candidate."""
        return tuple(self.base.effects) + (self.name,)


Strategy = Callable[[StartContext], Params | list[Params]]


def _with(p: Params, nominal: Params, eff: dict[str, float]) -> Params:
    """The current model's parameters, the nominal ones from ``nominal``, the effect's."""
    q = dict(p)
    q.update({k: nominal[k] for k in refit.NOMINAL_FREE})
    q.update(eff)
    return q


def friction_columns(ctx: StartContext) -> Params:
    """Dry friction: -sign(phid_i) columns in the equation-error fit, and friction of either
    drive alone or both."""
    p = ctx.base.params
    ee = equation_error.equation_error_system(ctx.data, ctx.start)
    extra = {
        "drive1": [("tau_c1", ee.cable_terms["sign1"] / p["r_1"])],
        "drive2": [("tau_c2", -ee.cable_terms["sign2"] / p["r_2"])],
    }
    nominal, _, c = equation_error.equation_error_fit(ctx.data, ctx.start, extra)
    t1, t2 = (max(c[k], 1e-4) for k in ("tau_c1", "tau_c2"))
    eff = {"tau_c1": t1, "tau_c2": t2}
    one = [{"tau_c1": t1, "tau_c2": 0.0}, {"tau_c1": 0.0, "tau_c2": t2}]
    scan = [{"tau_c1": 0.02, "tau_c2": 0.02}]
    scan += [{"tau_c1": 0.02, "tau_c2": 0.0}, {"tau_c1": 0.0, "tau_c2": 0.02}]
    cands = [_with(p, p, eff), _with(p, nominal, eff)] + [_with(p, p, e) for e in one + scan]
    return best_start(ctx.effects, cands, ctx.data, ctx.weights)


def active_set(ctx: StartContext) -> Params:
    """Slack cables: the equation-error fit with each cable's force columns zero where its
    tension is negative (the active set iterated)."""
    p = ctx.base.params
    nominal, _, _ = equation_error.equation_error_fit(ctx.data, ctx.start, slack=True)
    cands = [_with(p, p, {"cable_slack": 1.0}), _with(p, nominal, {"cable_slack": 1.0})]
    return best_start(ctx.effects, cands, ctx.data, ctx.weights)


def lag_scan(ctx: StartContext) -> Params:
    """A current lag: -di_i/dt columns in the equation-error fit (the lag's first-order
    effect) and a scan of the time constant from one sample to 20 ms."""
    p, data = ctx.base.params, ctx.data
    ee = equation_error.equation_error_system(data, ctx.start)
    extra = {
        "drive1": [("c1", ee.cable_terms["di1"] / p["r_1"])],
        "drive2": [("c2", -ee.cable_terms["di2"] / p["r_2"])],
    }
    nominal, _, c = equation_error.equation_error_fit(data, ctx.start, extra)
    lo, hi = 1.0 / data.fs, SCAN_MS[1] * 1e-3
    t1 = c["c1"] / nominal["k_t1"] if data.excited[0] else np.nan
    t2 = c["c2"] / nominal["k_t2"] if data.excited[1] else np.nan

    def clip(v: float) -> float:
        return min(max(v, lo), hi) if np.isfinite(v) else 2 * lo

    guess = clip(float(np.nanmean([t1, t2])))
    cands = [_with(p, p, {"T_a1": guess, "T_a2": guess})]
    cands.append(_with(p, nominal, {"T_a1": guess, "T_a2": guess}))
    if data.excited[0] and data.excited[1]:
        cands.append(_with(p, p, {"T_a1": clip(t1), "T_a2": clip(t2)}))
    for v in np.geomspace(lo, hi, 5):
        cands.append(_with(p, p, {"T_a1": float(v), "T_a2": float(v)}))
    return best_start(ctx.effects, cands, data, ctx.weights)


def output_delay(ctx: StartContext) -> Params:
    """A delay of the recorded x_n: `delay_scan` on the current model's simulation."""
    tau = delay_scan(ctx.data, ctx.base, ctx.band, ctx.weights)
    return _with(ctx.base.params, ctx.base.params, {"tau_d": tau})


def value_scan(ctx: StartContext) -> Params:
    """A plain scan: each of the record's values (`FitSpec.scan`) on all fitted keys alike,
    with the current model's parameters; the start of lowest training cost."""
    p, spec = ctx.base.params, FIT[ctx.name]
    cands = [_with(p, p, {k: v for k in spec.fitted}) for v in spec.scan]
    return best_start(ctx.effects, cands, ctx.data, ctx.weights)


def start_values(
    name: str,
    data: record.Data,
    base: CandidateResult,
    band: tuple[float, float],
    start: Params,
    weights: np.ndarray,
    free: tuple[str, ...] = (),
) -> list[Params]:
    """Starting points of a candidate, from the data, by the strategy its record names: the
    current model's parameters with the effect's from a scan over its physical range and,
    where they enter linearly, the equation-error fit of Eqs. (14)-(23) with its columns.
    ``free``: the base parameters refit with the effect (`FitSpec.also_free`, or none)."""
    c = StartContext(name, data, base, band, start, weights, free)
    out = STARTS[FIT[name].start](c)
    return out if isinstance(out, list) else [out]


def delay_scan(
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
MODE_MASS_RATIOS = (0.03, 0.15)  # modal masses of a mode added at the tip, relative to m
# frequencies whose best member is refit by one step before the start is chosen: a mode's
# start far off in share or damping costs more than one nearer zero before any step, so the
# raw training cost alone ranks the frequencies poorly
MODE_PROBES = 3
# a scanned frequency this far above the excited band's top gives the second start
ABOVE_BAND = 1.1


def mode_start(ctx: StartContext) -> list[Params]:
    """The second mode's start: a scan over the frequency at which it is seen
    (`mode_frequencies`) and, with the tip mass ``m`` free, the share of the static compliance
    it takes (`MODE_SHARES`, realized by `coupled_mode_start`), else its mass added at the tip
    with the parameter file's m kept (`MODE_MASS_RATIOS`).  Each member is simulated once on
    the current model's parameters; the best member of the `MODE_PROBES` frequencies of lowest
    training cost is refit by one step, and the stepped point of lowest cost is the start.

    With m free, the best member above the excited band is a second start: inside the band
    such a mode acts as a share of the static compliance, which a mode in the band mimics
    after one step, so the probes rank it low though the full refit from it ends lower."""
    p = ctx.base.params
    probes: list[tuple[float, Params]] = []
    above: list[tuple[float, Params]] = []
    for f_seen in mode_frequencies(ctx.data, ctx.base, ctx.start):
        if "m" in ctx.free:
            members = [coupled_mode_start(p, float(f_seen), share) for share in MODE_SHARES]
        else:
            members = [
                {"m_2": ratio * p["m"], "f_2": float(f_seen), "zeta_2": 0.03}
                for ratio in MODE_MASS_RATIOS
            ]
        cands = [{**p, **member} for member in members]
        probes.append(ranked_starts(ctx.effects, cands, ctx.data, ctx.weights)[0])
        if "m" in ctx.free and f_seen > ABOVE_BAND * ctx.band[1]:
            above.append(probes[-1])
    if not probes:
        return [{**p, **coupled_mode_start(p, 2.5 * ctx.band[1], MODE_SHARES[0])}]
    probes.sort(key=lambda cp: cp[0])
    groups = refit.variant_groups(ctx.name, ctx.effects, ctx.data, ctx.free)
    best, origin = probes[0], probes[0][1]
    for cost, p0 in probes[:MODE_PROBES]:
        if not np.isfinite(cost):
            continue
        f = refit.output_error_fit(ctx.effects, p0, ctx.data, groups, ctx.weights, max_iter=1)
        if f.cost < best[0]:
            best, origin = (f.cost, f.params), p0
    out = [best[1]]
    finite = [cp for cp in above if np.isfinite(cp[0])]
    if finite:
        second = min(finite, key=lambda cp: cp[0])[1]
        if second is not origin:
            out.append(second)
    return out


STARTS: dict[str, Strategy] = {
    "friction_columns": friction_columns,
    "active_set": active_set,
    "lag_scan": lag_scan,
    "delay_scan": output_delay,
    "mode_scan": mode_start,
    "value_scan": value_scan,
}
