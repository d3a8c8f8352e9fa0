"""The discrepancy workflow: where model and record disagree, which effects are missing, the gap.

Steps, each in a module of its own (`diagnose` runs them in this order on one record):

1. Baseline (`cabledamp.diagnosis.selection.baseline`): identify the paper's model
   (Eqs. (1)-(6)) on the training blocks of the record (equation-error start, then
   output-error refinement, `cabledamp.diagnosis.refit`), simulate it from the measured
   currents, cart position and tip force, and compute the gap on the held-out blocks:
   RMS(simulated - measured x_n) / RMS(measured x_n about its mean), both with the record's
   drift below 0.3 Hz removed (as the paper does, Sec. 2.1.2).  The baseline gets the same
   fitting effort as every candidate (the same iteration limit, several starting points), and
   it is refit again from every candidate's nominal parameters when those fit it better, so
   that an improvement belongs to the effect and not to a better refit of Eqs. (1)-(6).
2. Location (`cabledamp.diagnosis.locate.locate`): the residual in time, frequency and
   operating condition.
3. Candidates (`cabledamp.diagnosis.candidates.rank_candidates`): each named effect as a
   symbolic extension of the current model value, refit together with the nominal parameters
   (and the effects already added), started from the data (a delay and a lag scanned over
   0-20 ms, a second mode from above the first to 0.4 fs and at the residual spectrum's peaks,
   friction on either drive or both), scored by its held-out gap with a penalty per added
   parameter.  A candidate counts only when it beats the threshold its family earned on
   effect-free records *and* its fitted parameters are distinguishable from "absent" (more
   than two standard errors from zero, a delay or lag of at least one sample, a cable that
   does slacken).  A candidate that fails numerically is reported as failed and the run goes
   on.
4. Selection (`cabledamp.diagnosis.selection.select_effects`): forward selection -- the best
   passing effect is added, the model refit, and the remaining effects are tested against
   their thresholds with it in the model, until none passes.  The final gap is compared with
   the floor the record's own noise leaves (`cabledamp.diagnosis.locate.noise_floor`); a rest
   clearly above it ends the list of missing effects with "unexplained", localized by
   equation, frequency and operating condition.
5. Beyond the list (`cabledamp.diagnosis.discover`, `cabledamp.diagnosis.beyond`): terms
   proposed by sparse regression and confirmed on held-out data; with them in the model, a
   named effect that explained less than they did is tested again and withdrawn when it no
   longer passes.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import numpy as np

from cabledamp.core.errors import InputError
from cabledamp.core.params import PARAMETER_NAMES, TERM_KEY, Params
from cabledamp.derivation.effects import EFFECT_KEYS
from cabledamp.diagnosis import outputs, record
from cabledamp.diagnosis.beyond import add_discovered, refit_terms, withdraw_effects
from cabledamp.diagnosis.common import (
    Progress,
    in_record_order,
    quiet,
    without_effects,
    worker_pool,
)
from cabledamp.diagnosis.evidence import DiscoveredTerm, NoiseFloor, UnexplainedRest, Withdrawal
from cabledamp.diagnosis.result import CandidateResult, Diagnosis, Missing, Step, additions
from cabledamp.diagnosis.scores import channel_gaps
from cabledamp.diagnosis.selection import baseline, select_effects
from cabledamp.diagnosis.starts import excited_band

# The shortest record: every block (training or held out) at least MIN_BLOCK_S long after
# the burn-in, and LENGTH_MARGIN_S to spare.
MIN_BLOCK_S = 0.5
LENGTH_MARGIN_S = 1.0
MIN_SAMPLING_HZ = 200.0  # slower sampling leaves the excited band and a second mode unseen


def min_duration(n_blocks: int = 8) -> float:
    """The shortest record (s) the workflow takes when cut into ``n_blocks`` blocks."""
    return n_blocks * MIN_BLOCK_S + record.BURN_IN_S + LENGTH_MARGIN_S


def check_record(columns: dict[str, np.ndarray], source: str, n_blocks: int = 8) -> None:
    """Refuse records the workflow cannot use (raises InputError)."""
    t = columns["t"]
    fs = 1.0 / float(t[1] - t[0])
    duration = float(t[-1] - t[0])
    shortest = min_duration(n_blocks)
    if duration < shortest:
        raise InputError(
            source,
            "t",
            f"record too short for {n_blocks} held-out blocks; record >= {shortest:g} s",
        )
    if fs < MIN_SAMPLING_HZ:
        raise InputError(
            source, "t", f"sampling {fs:g} Hz is too slow; record at >= {MIN_SAMPLING_HZ:g} Hz"
        )
    spread = [float(np.std(columns[n])) for n in ("i1", "i2")]
    if max(spread) <= 0.0:
        raise InputError(source, "i1", "neither current varies; excite a drive (a sweep)")
    if float(np.std(columns["x_n"])) <= 0.0:
        raise InputError(source, "x_n", "the tip position is constant; check the channel")


def extended_parameters(start: Params, final: CandidateResult) -> Params:
    """The parameter file of the extended model: base keys, then the effects' keys."""
    out = {k: float(final.params[k]) for k in PARAMETER_NAMES}
    for k, v in without_effects(start).items():
        out.setdefault(k, v)
    for e in in_record_order(final.effects):
        for k in EFFECT_KEYS[e]:
            out[k] = float(final.params[k])
    for e in final.effects:
        if TERM_KEY.match(e):
            out[e] = float(final.params[e])
    return out


def _fitted_baseline(
    data: record.Data, start: Params, source: str, progress: Progress
) -> tuple[CandidateResult, np.ndarray, dict[str, np.ndarray]]:
    """`baseline`, with a record the paper model cannot be fitted to refused (InputError)."""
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
    return base, weights, ee_res


def _channel_gaps(
    data: record.Data, base: CandidateResult, steps: list[Step], final: CandidateResult
) -> dict[str, dict[str, float]]:
    """Held-out gaps per channel: the baseline, every candidate of every round, the final."""
    gaps = {"none": channel_gaps(base.fit.sim.y, data)} if base.fit else {}
    for st in steps:
        for c in st.ranking:
            if c.fit is not None and c.name not in gaps:
                gaps[c.name] = channel_gaps(c.fit.sim.y, data)
    if final.fit is not None:
        gaps["final"] = channel_gaps(final.fit.sim.y, data)
    return gaps


def _beyond_the_list(
    data: record.Data,
    final: CandidateResult,
    weights: np.ndarray,
    start: Params,
    steps: list[Step],
    progress: Progress,
    pool: ProcessPoolExecutor | None,
) -> tuple[CandidateResult, list[DiscoveredTerm], list[Withdrawal]]:
    """Step 5 for a rest above the floor: discovered terms in the model, and the named
    effects they make redundant withdrawn."""
    named_gap = final.gap
    progress("beyond the list: sparse regression of the equation residuals on a library")
    share = {e: before - after for e, before, after in additions(steps, final)}
    discovered, final = add_discovered(data, final, weights, pool)
    withdrawn: list[Withdrawal] = []
    if any(TERM_KEY.match(e) for e in final.effects):
        progress("the named effects tested again with the discovered terms")
        share["terms"] = named_gap - final.gap
        final, withdrawn = withdraw_effects(data, final, weights, start, share, pool)
        if withdrawn:
            discovered = refit_terms(discovered, final)
    return final, discovered, withdrawn


def diagnose(
    columns: dict[str, np.ndarray],
    start: Params,
    source: str = "<record>",
    progress: Progress = quiet,
    n_blocks: int = 8,
    workers: int | None = None,
) -> Diagnosis:
    """The whole workflow on one record; ``start`` gives geometry and beam."""
    from cabledamp.diagnosis.locate import locate, noise_floor, unexplained_rest

    check_record(columns, source, n_blocks)
    start = without_effects(start)
    progress("preparing the record: filtered derivatives, drift removal, blocks")
    data = record.prepare(columns, n_blocks=n_blocks)
    base, weights, ee_res = _fitted_baseline(data, start, source, progress)
    with worker_pool(workers) as pool:
        base, final, steps = select_effects(data, base, weights, start, progress, pool)
        missing = [st.added for st in steps if st.added is not None]
        progress("locating the residual: time, frequency, operating condition")
        band = excited_band(data)
        location = locate(data, base, final, ee_res, band)
        noise: NoiseFloor = noise_floor(data, final, band)
        rest: UnexplainedRest | None = None
        discovered: list[DiscoveredTerm] = []
        withdrawn: list[Withdrawal] = []
        named_gap = final.gap
        if final.gap > noise.unexplained_above:
            missing.append(Missing.UNEXPLAINED.value)
            rest = unexplained_rest(data, final, band, noise)
            final, discovered, withdrawn = _beyond_the_list(
                data, final, weights, start, steps, progress, pool
            )
            out = {w.effect for w in withdrawn}
            missing = [e for e in missing if e not in out]
    return Diagnosis(
        missing_effects=missing,
        gap_before=base.gap,
        gap_after=final.gap,
        parameters=extended_parameters(start, final),
        baseline=base,
        final=final,
        steps=steps,
        data=data,
        start=start,
        location=location,
        noise=noise,
        channel_gaps=_channel_gaps(data, base, steps, final),
        rest=rest,
        discovered=discovered,
        withdrawn=withdrawn,
        unexplained_gap=named_gap,
        source=source,
    )
