"""Steps 1 and 4 of the discrepancy workflow: the paper model identified fairly (`baseline`)
and the forward selection of named effects (`select_effects`).

The baseline gets the same fitting effort as every candidate, and the current model is refit
again from every candidate's nominal parameters when those fit it better (`polish`), so that
an improvement belongs to the effect and not to a better refit of Eqs. (1)-(6).
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from cabledamp.core.params import Params
from cabledamp.diagnosis import equation_error, record, refit
from cabledamp.diagnosis.candidates import (
    fit_model,
    model_result,
    rank_candidates,
    rank_key,
    score_against,
)
from cabledamp.diagnosis.common import Progress, quiet, untried
from cabledamp.diagnosis.result import CandidateResult, Status, Step
from cabledamp.diagnosis.scores import training_cost
from cabledamp.diagnosis.starts import excited_band

MAX_EFFECTS = 3  # forward selection adds at most this many named effects


def baseline(
    data: record.Data, start: Params, progress: Progress = quiet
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
    base = model_result("none", (), f, data, None, 0)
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
    return model_result(current.name, current.effects, f, data, None, 0)


def polish(
    current: CandidateResult,
    ranking: list[CandidateResult],
    data: record.Data,
    weights: np.ndarray,
) -> tuple[CandidateResult, list[CandidateResult]]:
    """Fair comparison: the current model refit from each candidate's nominal parameters
    when they fit it better; the candidates' improvements against the improved model."""
    for c in ranking:
        if c.status == Status.FAILED:
            continue
        better = _refit_from(current, c.params, data, weights)
        if better is not None:
            current = dataclasses.replace(
                better,
                improvement=current.improvement,
                threshold=current.threshold,
                encoder_improvement=current.encoder_improvement,
                n_added=current.n_added,
                nominal_shift=current.nominal_shift,
                name=current.name,
            )
    scored = [c if c.status == Status.FAILED else score_against(c, current) for c in ranking]
    return current, sorted(scored, key=rank_key)


def encoders_open(data: record.Data, current: CandidateResult) -> bool:
    """The encoders' held-out test applies: the current model's x_n gap is within
    `UNEXPLAINED_RATIO` times the floor the record's noise leaves
    (`cabledamp.diagnosis.locate.noise_floor`)."""
    from cabledamp.diagnosis.locate import UNEXPLAINED_RATIO, noise_floor

    floor = noise_floor(data, current, excited_band(data))
    return bool(current.gap <= UNEXPLAINED_RATIO * floor.gap_floor)


def encoders_closed(ranking: list[CandidateResult]) -> list[CandidateResult]:
    """The candidates with the encoders' test off (`encoders_open` does not hold), re-ranked."""
    off = [dataclasses.replace(c, encoder_threshold=float("inf")) for c in ranking]
    return sorted(off, key=rank_key)


def select_effects(
    data: record.Data,
    base: CandidateResult,
    weights: np.ndarray,
    start: Params,
    progress: Progress = quiet,
    pool: ProcessPoolExecutor | None = None,
) -> tuple[CandidateResult, CandidateResult, list[Step]]:
    """Forward selection: add the best passing effect, refit, test the rest with it in the
    model; stop when none passes.  Returns the (fairly refit) baseline, the final model and
    the rounds."""
    current = base
    steps: list[Step] = []
    first = True
    while len(current.effects) < MAX_EFFECTS:
        names = untried(current.effects)
        label = " + ".join(current.effects) or "paper model"
        progress(f"selection round {len(steps) + 1}: candidates against {label}")
        ranking = rank_candidates(data, current, weights, start, progress, names, pool)
        current, ranking = polish(current, ranking, data, weights)
        if not encoders_open(data, current):
            ranking = encoders_closed(ranking)
        if first:
            base, first = current, False
        passing = [c for c in ranking if c.passes]
        added = passing[0].name if passing else None
        steps.append(Step(tuple(current.effects), current.gap, ranking, added))
        if added is None:
            break
        current = next(c for c in ranking if c.name == added)
    return base, current, steps
