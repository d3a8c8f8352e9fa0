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
5. Beyond the list (`cabledamp.diagnosis.discover`): terms proposed by sparse regression and
   confirmed on held-out data; with them in the model, a named effect that explained less
   than they did is tested again and withdrawn when it no longer passes (`withdraw_effects`).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np

from cabledamp.core.errors import InputError
from cabledamp.core.params import PARAMETER_NAMES, TERM_KEY, Params
from cabledamp.derivation.effects import EFFECT_KEYS, EFFECT_NAMES, FIT
from cabledamp.diagnosis import equation_error, outputs, record, refit
from cabledamp.diagnosis.absence import absent_reason
from cabledamp.diagnosis.result import CandidateResult, Diagnosis, Step, additions
from cabledamp.diagnosis.scores import best_start, channel_gaps, held_out_gap, training_cost
from cabledamp.diagnosis.starts import excited_band, start_values

# Penalty per added parameter on the held-out gap (score = gap * (1 + PENALTY * n_added)).
PENALTY = 0.01
# A candidate is named only when its penalized held-out gap is below (1 - threshold) times
# the current model's, the threshold its record gives (`FitSpec.threshold`).  Set from the
# calibration family (benchmarks/bench_diagnose.py --calibrate 8, docs/diagnose.md): against a
# model lacking nothing no wrong candidate distinguishable from absent improved x_n's gap by
# more than +0.040 (a second mode; no wrong friction, lag or slack distinguishable from absent
# improved it at all).  The scanned families (a delay or a mode frequency is a scan over a
# continuum and fits noise more readily than a fixed structure) have 0.08, twice that; the
# fixed structures 0.06.

# A candidate whose x_n gap is not worse passes too when the drive encoders' held-out gaps
# improve by more than this (mean of the two ratios, penalized as the score): an effect seen
# mostly in the drives.  Set from the calibration records (benchmarks/bench_diagnose.py
# --calibrate, docs/diagnose.md).  Only while the current model leaves x_n within
# UNEXPLAINED_RATIO times the record's noise floor (`encoders_open`): where x_n still shows a
# large discrepancy, the effect that explains it must show there.
ENCODER_THRESHOLD = 0.10

MAX_ITER = 8  # Jacobians (iterations) of every model's refit, the baseline included
MAX_EFFECTS = 3  # forward selection adds at most this many named effects
# a candidate whose first refit step lowers the training cost by less than this fraction is
# not refined further (its held-out gap could not beat any threshold above)
EARLY_STOP = 0.02

Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    return None


# --------------------------------------------------------------------------------------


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
        name,
        f.params,
        eff,
        std,
        gap,
        score,
        0.0,
        FIT[name].threshold if name in FIT else 0.0,
        n_added,
        shift,
        f,
        effects,
        encoder_gaps=(held_out_gap(f.sim.y, data, 1), held_out_gap(f.sim.y, data, 2)),
        encoder_threshold=ENCODER_THRESHOLD,
    )
    if reference is not None:
        score_against(out, reference)
    return out


def score_against(c: CandidateResult, reference: CandidateResult) -> None:
    """A candidate's penalized held-out improvements against the current model: on x_n and
    on the two drive encoders."""
    factor = 1.0 + PENALTY * c.n_added
    c.improvement = 1.0 - c.score / reference.gap if reference.gap > 0 else 0.0
    ratios = [g / r for g, r in zip(c.encoder_gaps, reference.encoder_gaps, strict=True) if r > 0]
    c.encoder_improvement = 1.0 - factor * float(np.mean(ratios)) if ratios else float("nan")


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
    first = refit.output_error_fit((), ee, data, refit.nominal_groups(), weights, max_iter=1)
    if not np.isfinite(first.cost):  # e.g. cables slack so often that Eq. (1)'s LS degenerates
        first = refit.output_error_fit(
            (), dict(start), data, refit.nominal_groups(), weights, max_iter=1
        )
    res = data.y[data.train] - first.sim.y[data.train]
    rms = np.sqrt(np.mean(res**2, axis=0))
    if np.all(np.isfinite(rms)):
        weights = 1.0 / np.maximum(rms, 1e-30)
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
    if not training_cost(current.effects, q, data, weights) < current.fit.cost * (1 - 1e-6):
        return None
    f = fit_model(current.effects, [q], data, weights)
    if not f.cost < current.fit.cost:
        return None
    return _model_result(current.name, current.effects, f, data, None, 0)


def variants(name: str) -> list[tuple[str, ...]]:
    """The refits of one effect: with the base parameters it frees (`FitSpec.also_free`) free,
    and, where it frees any, with them held."""
    spec = FIT[name]
    return [tuple(spec.also_free)] + ([()] if spec.also_free else [])


def best_variant(outs: list[CandidateResult]) -> CandidateResult:
    """Of an effect's refits, the better-scoring one whose parameters are distinguishable from
    absent (with the freed parameters free the effect may become indistinguishable where the
    record shows only what they do); a failed refit only when all failed."""
    ok = [c for c in outs if c.status == "ok"]
    ran = [c for c in outs if c.status != "failed"]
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
    effects = tuple(e for e in EFFECT_NAMES if e in base.effects or e == name)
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
    out = _model_result(name, effects, best, data, base, len(own_groups))
    # the candidate's own parameters only, for its ranking line
    own = set(EFFECT_KEYS[name]) | set(FIT[name].fitted)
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
        FIT[name].threshold if name in FIT else 0.0,
        0,
        {},
        None,
        base.effects,
        "failed",
        f"{type(err).__name__}: {err}".strip()[:200],
    )


def _refit_safe(args: tuple) -> CandidateResult:
    name, data, base, weights, band, start, free = args
    try:
        return refit_variant(name, data, base, weights, band, start, free)
    except Exception as err:  # noqa: BLE001 - a failing candidate is reported, the run goes on
        return failed_candidate(name, base, err)


def _collected(fut: Future, name: str, base: CandidateResult) -> CandidateResult:
    try:
        return fut.result()
    except Exception as err:  # noqa: BLE001 - a lost worker fails its refit only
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
    penalized gap.  With a pool, the refits (`variants`) are run in parallel processes, the
    effects with more than one refit first (they take longest)."""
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
            _refit_safe(t) if futures is None else _collected(futures[j], name, base)
            for j, t in enumerate(tasks)
            if t[0] == name
        ]
        c = best_variant(outs)
        progress(_line(c))
        out.append(c)
    return sorted(out, key=_sort_key)


def _line(c: CandidateResult) -> str:
    if c.status == "failed":
        return f"result: candidate {c.name:<18} failed ({c.note})"
    return (
        f"result: candidate {c.name:<18} gap {c.gap:.4f} improvement {c.improvement:+.3f} "
        f"(threshold {c.threshold:.2f}), encoders {c.encoder_improvement:+.3f} "
        f"({c.encoder_threshold:.2f}): {c.verdict}"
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
            better.encoder_improvement = current.encoder_improvement
            better.n_added, better.nominal_shift = current.n_added, current.nominal_shift
            better.name = current.name
            current = better
    for c in ranking:
        if c.status != "failed":
            score_against(c, current)
    return current, sorted(ranking, key=_sort_key)


def encoders_open(data: record.Data, current: CandidateResult) -> bool:
    """The encoders' held-out test applies: the current model's x_n gap is within
    `UNEXPLAINED_RATIO` times the floor the record's noise leaves
    (`cabledamp.diagnosis.locate.noise_floor`)."""
    from cabledamp.diagnosis.locate import UNEXPLAINED_RATIO, noise_floor

    floor = noise_floor(data, current, excited_band(data))
    return bool(current.gap <= UNEXPLAINED_RATIO * float(floor["gap_floor"]))  # type: ignore[arg-type]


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
        if not encoders_open(data, current):
            for c in ranking:
                c.encoder_threshold = float("inf")
            ranking = sorted(ranking, key=_sort_key)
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
    except outputs.NUMERICAL_ERRORS as err:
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
        withdrawn: list[dict[str, object]] = []
        named_gap = final.gap
        if final.gap > float(noise["unexplained_above"]):  # type: ignore[arg-type]
            missing.append("unexplained")
            rest = unexplained_rest(data, final, band, noise)
            progress("beyond the list: sparse regression of the equation residuals on a library")
            share = {e: before - after for e, before, after in additions(steps, final)}
            discovered, final = _discover(data, final, weights, pool)
            if any(TERM_KEY.match(e) for e in final.effects):
                progress("the named effects tested again with the discovered terms")
                share["terms"] = named_gap - final.gap
                final, withdrawn = withdraw_effects(data, final, weights, start, share, pool)
                out = {str(w["effect"]) for w in withdrawn}
                missing = [e for e in missing if e not in out]
                if withdrawn:
                    _refit_terms(discovered, final)
            params = extended_parameters(start, final)
            if final.fit is not None:
                gaps["final"] = channel_gaps(final.fit.sim.y, data)
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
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
        withdrawn=withdrawn,
        unexplained_gap=named_gap,
        source=source,
    )


def _without(args: tuple) -> CandidateResult:
    """The final model refit without one of its named effects (its freed base parameters back
    at the parameter file's values), scored as the reference the effect is tested against."""
    name, final, data, weights, start = args
    effects = tuple(e for e in final.effects if e != name)
    named = tuple(e for e in effects if e in FIT)
    terms = tuple((k,) for k in effects if TERM_KEY.match(k))
    p0 = dict(final.params)
    p0.update({k: start[k] for k in FIT[name].also_free if k in start})
    groups = refit.model_groups(named, data) + terms
    f = refit.output_error_fit(effects, p0, data, groups, weights, max_iter=MAX_ITER)
    if not np.isfinite(f.cost):
        raise FloatingPointError("the model without the effect does not simulate the record")
    return _model_result("without " + name, effects, f, data, None, 0)


def _without_safe(args: tuple) -> CandidateResult:
    try:
        return _without(args)
    except Exception as err:  # noqa: BLE001 - an effect it cannot test again stays named
        return failed_candidate(args[0], args[1], err)


def withdraw_effects(
    data: record.Data,
    final: CandidateResult,
    weights: np.ndarray,
    start: Params,
    share: dict[str, float],
    pool: ProcessPoolExecutor | None = None,
) -> tuple[CandidateResult, list[dict[str, object]]]:
    """Backward check once terms beyond the list are in the model (``final``): a named effect
    that lowered the gap less than the terms did (``share``: its drop when it was added) is
    tested again as in the forward selection, now against the model with the terms and
    without it (refit); the weakest that no longer passes is withdrawn, and the rest tested
    again.  Such an effect took a small part of a larger unlisted one and stood in for it; an
    effect that explained most of the gap is kept even where a term refines its form."""
    withdrawn: list[dict[str, object]] = []
    terms_share = share.get("terms", 0.0)
    while True:
        named = [e for e in final.effects if e in FIT and share.get(e, np.inf) < terms_share]
        tasks = [(e, final, data, weights, start) for e in named]
        if pool is not None and len(tasks) > 1:
            futures = [pool.submit(_without_safe, t) for t in tasks]
            refs = [_collected(fut, t[0], final) for fut, t in zip(futures, tasks, strict=True)]
        else:
            refs = [_without_safe(t) for t in tasks]
        tests = []
        for e, ref in zip(named, refs, strict=True):
            if ref.status == "failed":
                continue
            n_own = len(refit.effect_groups(e, data))
            c = dataclasses.replace(
                final,
                name=e,
                n_added=n_own,
                score=final.gap * (1.0 + PENALTY * n_own),
                threshold=FIT[e].threshold,
                status="ok",
            )
            score_against(c, ref)
            if not encoders_open(data, ref):
                c.encoder_threshold = float("inf")
            tests.append((c, ref))
        failing = [(c, ref) for c, ref in tests if not c.passes]
        if not failing:
            return final, withdrawn
        c, ref = min(failing, key=lambda t: t[0].improvement)
        withdrawn.append(
            {
                "effect": c.name,
                "improvement": c.improvement,
                "threshold": c.threshold,
                "encoder_improvement": c.encoder_improvement,
                "gap_with": final.gap,
                "gap_without": ref.gap,
            }
        )
        ref.name = final.name
        final = ref


def _refit_terms(discovered: list[dict[str, object]], final: CandidateResult) -> None:
    """The parameter file's term as refit with the model that remains."""
    from cabledamp.diagnosis.discover import expression

    for t in discovered:
        if t.get("in_parameter_file"):
            coefs = {k: float(final.params[k]) for k in t["coefficients"]}  # type: ignore[attr-defined]
            t.update(coefficients=coefs, expression=expression(coefs), gap_after=final.gap)


def _discover(
    data: record.Data,
    final: CandidateResult,
    weights: np.ndarray,
    pool: ProcessPoolExecutor | None = None,
) -> tuple[list[dict[str, object]], CandidateResult]:
    """Discovered terms that pass the held-out test; the final model with the best equation
    term added (the model the parameter file describes)."""
    from cabledamp.diagnosis.discover import discover

    try:
        terms = discover(data, final, weights, pool)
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
