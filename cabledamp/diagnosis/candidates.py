"""Step 3 of the discrepancy workflow: each named effect refit against the current model and
scored by its penalized held-out gap (`rank_candidates`).

A candidate is the current model extended by one effect, refit together with the nominal
parameters (and the effects already added) from data-driven starts
(`cabledamp.diagnosis.starts`).  It counts only when it beats the threshold its family earned
on effect-free records and its parameters are distinguishable from absent
(`cabledamp.diagnosis.absence`); a candidate that fails numerically is reported as failed and
the run goes on.
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import Future, ProcessPoolExecutor

import numpy as np

from cabledamp.core.params import Params
from cabledamp.derivation import calibration
from cabledamp.derivation.effects import EFFECT_KEYS, FIT
from cabledamp.diagnosis import outputs, record, refit
from cabledamp.diagnosis.absence import absent_reason
from cabledamp.diagnosis.common import Progress, in_record_order, quiet, untried
from cabledamp.diagnosis.result import CandidateResult, Status
from cabledamp.diagnosis.scores import best_start, held_out_gap
from cabledamp.diagnosis.starts import excited_band, start_values

# Penalty per added parameter on the held-out gap (score = gap * (1 + PENALTY * n_added)).
PENALTY = 0.01
# A candidate is named only when its penalized held-out gap is below (1 - threshold) times
# the current model's, the threshold its record gives (`FitSpec.threshold`).  The thresholds
# and the largest improvement a wrong candidate reached are in `cabledamp.derivation.calibration`,
# their evidence in benchmarks/results/diagnose-calibration.md (benchmarks/bench_diagnose.py
# --calibrate 8).
CALIBRATED_WRONG_IMPROVEMENT = calibration.WRONG_IMPROVEMENT

# A candidate whose x_n gap is not worse passes too when the drive encoders' held-out gaps
# improve by more than this (mean of the two ratios, penalized as the score): an effect seen
# mostly in the drives; calibrated with the thresholds (benchmarks/results/
# diagnose-calibration.md).  Only while the current model leaves x_n within
# UNEXPLAINED_RATIO times the record's noise floor (`encoders_open`): where x_n still shows a
# large discrepancy, the effect that explains it must show there.
ENCODER_THRESHOLD = calibration.ENCODER_THRESHOLD

MAX_ITER = 8  # Jacobians (iterations) of every model's refit, the baseline included
# a candidate whose first refit step lowers the training cost by less than this fraction is
# not refined further (its held-out gap could not beat any threshold above)
EARLY_STOP = 0.02


def model_result(
    name: str,
    effects: tuple[str, ...],
    f: refit.Fit,
    data: record.Data,
    reference: CandidateResult | None,
    n_added: int,
) -> CandidateResult:
    """A refit model scored: its held-out gaps, its effect parameters, and, against a
    reference, its penalized improvements (`score_against`)."""
    gap = held_out_gap(f.sim.y, data)
    score = gap * (1.0 + PENALTY * n_added)
    f.params = outputs.modal_to_physical(f.params)
    eff: dict[str, float] = {}
    for e in effects:
        eff.update({k: f.params[k] for k in EFFECT_KEYS.get(e, (e,))})
        if e in FIT:
            eff.update({k: f.params[k] for k in FIT[e].fitted})
    std = {k: v for k, v in f.std.items() if k in eff or k in refit.NOMINAL_FREE}
    shift = {}
    if reference is not None:
        shift = {
            k: (f.params[k] - reference.params[k]) / reference.params[k]
            for k in refit.NOMINAL_FREE
            if reference.params[k] != 0
        }
    out = CandidateResult(
        name=name,
        params=f.params,
        effect_params=eff,
        std=std,
        gap=gap,
        score=score,
        improvement=0.0,
        threshold=FIT[name].threshold if name in FIT else 0.0,
        n_added=n_added,
        nominal_shift=shift,
        fit=f,
        effects=effects,
        encoder_gaps=(held_out_gap(f.sim.y, data, 1), held_out_gap(f.sim.y, data, 2)),
        encoder_threshold=ENCODER_THRESHOLD,
    )
    if reference is not None:
        out = score_against(out, reference)
    return out


def score_against(c: CandidateResult, reference: CandidateResult) -> CandidateResult:
    """A candidate with its penalized held-out improvements against the current model: on
    x_n and on the two drive encoders."""
    factor = 1.0 + PENALTY * c.n_added
    improvement = 1.0 - c.score / reference.gap if reference.gap > 0 else 0.0
    ratios = [g / r for g, r in zip(c.encoder_gaps, reference.encoder_gaps, strict=True) if r > 0]
    encoder = 1.0 - factor * float(np.mean(ratios)) if ratios else float("nan")
    return dataclasses.replace(c, improvement=improvement, encoder_improvement=encoder)


def fit_model(
    effects: tuple[str, ...],
    starts: list[Params],
    data: record.Data,
    weights: np.ndarray,
    max_iter: int = MAX_ITER,
) -> refit.Fit:
    """Output-error fit of a model (nominal and effect parameters) from its best start."""
    p0 = best_start(effects, starts, data, weights) if len(starts) > 1 else starts[0]
    return refit.output_error_fit(
        effects, p0, data, refit.model_groups(effects, data), weights, max_iter=max_iter
    )


def variants(name: str) -> list[tuple[str, ...]]:
    """The refits of one effect: with the base parameters it frees (`FitSpec.also_free`) free,
    and, where it frees any, with them held."""
    spec = FIT[name]
    return [tuple(spec.also_free)] + ([()] if spec.also_free else [])


def best_variant(outs: list[CandidateResult]) -> CandidateResult:
    """Of an effect's refits, the better-scoring one whose parameters are distinguishable from
    absent (with the freed parameters free the effect may become indistinguishable where the
    record shows only what they do); a failed refit only when all failed."""
    ok = [c for c in outs if c.status == Status.OK]
    ran = [c for c in outs if c.status != Status.FAILED]
    return min(ok or ran or outs, key=lambda c: c.score)


def refit_candidate(
    name: str,
    data: record.Data,
    base: CandidateResult,
    weights: np.ndarray,
    band: tuple[float, float],
    start: Params,
    max_iter: int = MAX_ITER,
) -> CandidateResult:
    """Step 3 for one effect: refit it with the current model's parameters (`variants`);
    score it; keep the `best_variant`."""
    return best_variant(
        [refit_variant(name, data, base, weights, band, start, v, max_iter) for v in variants(name)]
    )


def refit_variant(
    name: str,
    data: record.Data,
    base: CandidateResult,
    weights: np.ndarray,
    band: tuple[float, float],
    start: Params,
    free: tuple[str, ...],
    max_iter: int = MAX_ITER,
) -> CandidateResult:
    """One refit of an effect with ``free`` of the base parameters it frees left free."""
    effects = in_record_order((*base.effects, name))
    groups = refit.variant_groups(name, effects, data, free)
    own_groups = refit.variant_groups(name, effects, data, free, own=True)
    starts = start_values(name, data, base, band, start, weights, free)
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
    out = model_result(name, effects, best, data, base, len(own_groups))
    # the candidate's own parameters only, for its ranking line
    own = set(EFFECT_KEYS[name]) | set(FIT[name].fitted)
    out = dataclasses.replace(out, own=tuple(k for k in out.effect_params if k in own))
    if not np.isfinite(out.gap):
        raise FloatingPointError("non-finite held-out gap")
    reason = absent_reason(out, data)
    if reason:
        out = dataclasses.replace(out, status=Status.ABSENT, note=reason)
    return out


def failed_candidate(name: str, base: CandidateResult, err: BaseException) -> CandidateResult:
    """The ranking line of a candidate whose refit failed numerically."""
    nan = float("nan")
    return CandidateResult(
        name=name,
        params=dict(base.params),
        effect_params={},
        std={},
        gap=nan,
        score=nan,
        improvement=nan,
        threshold=FIT[name].threshold if name in FIT else 0.0,
        n_added=0,
        nominal_shift={},
        fit=None,
        effects=base.effects,
        status=Status.FAILED,
        note=f"{type(err).__name__}: {err}".strip()[:200],
    )


def _refit_safe(args: tuple) -> CandidateResult:
    name, data, base, weights, band, start, free = args
    try:
        return refit_variant(name, data, base, weights, band, start, free)
    except Exception as err:  # noqa: BLE001 - a failing candidate is reported, the run goes on
        return failed_candidate(name, base, err)


def collected(fut: Future, name: str, base: CandidateResult) -> CandidateResult:
    """A refit's result from a worker; a lost worker fails that refit only."""
    try:
        return fut.result()
    except Exception as err:  # noqa: BLE001 - a lost worker fails its refit only
        return failed_candidate(name, base, err)


def rank_key(c: CandidateResult) -> tuple[int, float]:
    """The ranking's order: passing first, then ok, absent, failed; by score within."""
    rank = {Status.OK: 0, Status.ABSENT: 1, Status.FAILED: 2}[c.status]
    return (0 if c.passes else 1 + rank, c.score if np.isfinite(c.score) else np.inf)


def rank_candidates(
    data: record.Data,
    base: CandidateResult,
    weights: np.ndarray,
    start: Params,
    progress: Progress = quiet,
    names: tuple[str, ...] | None = None,
    pool: ProcessPoolExecutor | None = None,
) -> list[CandidateResult]:
    """Every effect not yet in the model refit and scored; passing ones first, then by
    penalized gap.  With a pool, the refits (`variants`) are run in parallel processes, the
    effects with more than one refit first (they take longest)."""
    names = untried(base.effects) if names is None else names
    band = excited_band(data)
    tasks = [(name, data, base, weights, band, start, v) for name in names for v in variants(name)]
    tasks.sort(key=lambda t: -len(variants(t[0])))
    futures = (
        None if pool is None or len(tasks) < 2 else [pool.submit(_refit_safe, t) for t in tasks]
    )
    out: list[CandidateResult] = []
    for name in names:
        if futures is None:
            progress(f"candidate {name}: refit with the nominal parameters")
        outs = [
            _refit_safe(t) if futures is None else collected(futures[j], name, base)
            for j, t in enumerate(tasks)
            if t[0] == name
        ]
        c = best_variant(outs)
        progress(_line(c))
        out.append(c)
    return sorted(out, key=rank_key)


def _line(c: CandidateResult) -> str:
    if c.status == Status.FAILED:
        return f"result: candidate {c.name:<18} failed ({c.note})"
    return (
        f"result: candidate {c.name:<18} gap {c.gap:.4f} improvement {c.improvement:+.3f} "
        f"(threshold {c.threshold:.2f}), encoders {c.encoder_improvement:+.3f} "
        f"({c.encoder_threshold:.2f}): {c.verdict}"
    )
