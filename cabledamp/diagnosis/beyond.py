"""Step 5 of the discrepancy workflow, beyond the list of named effects: the best confirmed
discovered term in the final model (`add_discovered`, search in `cabledamp.diagnosis.discover`),
and the named effects it makes redundant tested again and withdrawn (`withdraw_effects`).
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from cabledamp.core.params import TERM_KEY, Params
from cabledamp.derivation.effects import FIT
from cabledamp.diagnosis import record, refit
from cabledamp.diagnosis.candidates import (
    MAX_ITER,
    PENALTY,
    collected,
    failed_candidate,
    model_result,
    score_against,
)
from cabledamp.diagnosis.evidence import DiscoveredTerm, Withdrawal
from cabledamp.diagnosis.result import CandidateResult, Status
from cabledamp.diagnosis.selection import encoders_open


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
    return model_result("without " + name, effects, f, data, None, 0)


def _without_safe(args: tuple) -> CandidateResult:
    try:
        return _without(args)
    except Exception as err:  # noqa: BLE001 - an effect it cannot test again stays named
        return failed_candidate(args[0], args[1], err)


def _tested_again(
    data: record.Data, final: CandidateResult, name: str, ref: CandidateResult
) -> CandidateResult:
    """A named effect of ``final`` scored as a candidate against ``ref``, the model without
    it."""
    n_own = len(refit.effect_groups(name, data))
    c = dataclasses.replace(
        final,
        name=name,
        n_added=n_own,
        score=final.gap * (1.0 + PENALTY * n_own),
        threshold=FIT[name].threshold,
        status=Status.OK,
    )
    c = score_against(c, ref)
    if not encoders_open(data, ref):
        c = dataclasses.replace(c, encoder_threshold=float("inf"))
    return c


def withdraw_effects(
    data: record.Data,
    final: CandidateResult,
    weights: np.ndarray,
    start: Params,
    share: dict[str, float],
    pool: ProcessPoolExecutor | None = None,
) -> tuple[CandidateResult, list[Withdrawal]]:
    """Backward check once terms beyond the list are in the model (``final``): a named effect
    that lowered the gap less than the terms did (``share``: its drop when it was added) is
    tested again as in the forward selection, now against the model with the terms and
    without it (refit); the weakest that no longer passes is withdrawn, and the rest tested
    again.  Such an effect took a small part of a larger unlisted one and stood in for it; an
    effect that explained most of the gap is kept even where a term refines its form."""
    withdrawn: list[Withdrawal] = []
    terms_share = share.get("terms", 0.0)
    while True:
        named = [e for e in final.effects if e in FIT and share.get(e, np.inf) < terms_share]
        tasks = [(e, final, data, weights, start) for e in named]
        if pool is not None and len(tasks) > 1:
            futures = [pool.submit(_without_safe, t) for t in tasks]
            refs = [collected(fut, t[0], final) for fut, t in zip(futures, tasks, strict=True)]
        else:
            refs = [_without_safe(t) for t in tasks]
        tests = [
            (_tested_again(data, final, e, ref), ref)
            for e, ref in zip(named, refs, strict=True)
            if ref.status != Status.FAILED
        ]
        failing = [(c, ref) for c, ref in tests if not c.passes]
        if not failing:
            return final, withdrawn
        c, ref = min(failing, key=lambda t: t[0].improvement)
        withdrawn.append(
            Withdrawal(
                effect=c.name,
                improvement=c.improvement,
                threshold=c.threshold,
                encoder_improvement=c.encoder_improvement,
                gap_with=final.gap,
                gap_without=ref.gap,
            )
        )
        final = dataclasses.replace(ref, name=final.name)


def refit_terms(discovered: list[DiscoveredTerm], final: CandidateResult) -> list[DiscoveredTerm]:
    """The parameter file's term as refit with the model that remains."""
    from cabledamp.diagnosis.discover import expression

    out = []
    for t in discovered:
        if t.in_parameter_file:
            coefs = {k: float(final.params[k]) for k in t.coefficients}
            t = dataclasses.replace(
                t, coefficients=coefs, expression=expression(coefs), gap_after=final.gap
            )
        out.append(t)
    return out


def add_discovered(
    data: record.Data,
    final: CandidateResult,
    weights: np.ndarray,
    pool: ProcessPoolExecutor | None = None,
) -> tuple[list[DiscoveredTerm], CandidateResult]:
    """Discovered terms that pass the held-out test; the final model with the best equation
    term added (the model the parameter file describes)."""
    from cabledamp.diagnosis.discover import discover

    try:
        terms = discover(data, final, weights, pool)
    except Exception as err:  # noqa: BLE001 - the search is optional, the diagnosis stands
        failed = DiscoveredTerm(equation="", expression="", failed=f"{type(err).__name__}: {err}")
        return [failed], final
    for t in terms:
        f = t.fit
        if t.in_parameter_file and isinstance(f, refit.Fit):
            keys = tuple(sorted(t.coefficients))
            model = model_result("discovered_terms", f.effects, f, data, final, len(keys))
            return terms, dataclasses.replace(model, effects=tuple(final.effects) + keys)
    return terms, final
