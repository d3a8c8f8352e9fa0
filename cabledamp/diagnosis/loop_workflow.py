"""The discrepancy workflow on a closed-loop record: the controller that ran, in the model's loop.

For the Sec. 4 test (the embedded controller running, a shaker force at the tip) the model is
run in closed loop with that controller from the measured force (`loop_fit.LoopSimulator`), and
every sensor channel is compared in its own noise units (`loop_fit.noise_model`: the sensor
noise fed back through the loop), so a model without error scores about 1.

1. Baseline: the nominal parameters the record identifies (``refit.NOMINAL_FREE``) refit in
   closed loop; the noise model is formed again with the refit model.
2. Candidates: each named effect added to the current model, started from the values its
   record's closed-loop part names (`cabledamp.derivation.effects.LoopSpec`, the strategies
   in `cabledamp.diagnosis.loop_effects`), refit together with the nominal parameters (in
   worker processes, `cabledamp.diagnosis.common.workers`; an effect not smooth in its
   parameters by a profile), and judged in the current model's noise model.  It passes when
   its held-out score falls by at least `MIN_IMPROVEMENT` of the current one and by
   `MIN_SCORE_FALL`, and its parameters are distinguishable from absent (the record's test).
   Where none passes and the current model leaves more than noise (`UNEXPLAINED_SCORE`),
   each is judged in its own noise model instead (`comparable_score`): an effect that
   changes how the noise feeds through the loop, as a lag near the crossover does, is seen
   only there.  An effect the record cannot show (a record's condition, such as cables the
   controller keeps taut) is not tried.
3. Forward selection: the best passing effect is added and the rest tested again with it,
   for at most `MAX_ROUNDS` rounds.  A final score above `UNEXPLAINED_SCORE` ends the list
   with "unexplained".
"""

from __future__ import annotations

import enum
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np

from cabledamp.control.embedded import EmbeddedController
from cabledamp.core.params import Params
from cabledamp.diagnosis import refit
from cabledamp.diagnosis.common import (
    Progress,
    fitted_only_keys,
    quiet,
    untried,
    without_effects,
    worker_pool,
)
from cabledamp.diagnosis.loop_damping import Damping
from cabledamp.diagnosis.loop_effects import absent_in_loop, fit_candidate, loop_starts, not_tried
from cabledamp.diagnosis.loop_fit import (
    BASELINE_FTOL,
    LoopFit,
    LoopSimulator,
    NoiseModel,
    fit_loop,
    noise_model,
)
from cabledamp.diagnosis.loop_fit import score as score_outputs
from cabledamp.diagnosis.loop_record import CHANNELS, LoopRecord, prepare_loop_record
from cabledamp.diagnosis.outputs import NUMERICAL_ERRORS, modal_to_physical
from cabledamp.diagnosis.result import (
    CandidateSummary,
    DiagnosisResult,
    Missing,
    RoundSummary,
    Status,
    Workflow,
)

MIN_IMPROVEMENT = 0.10  # least relative fall of the held-out score that names an effect
# and least absolute fall, in units of the record's noise: near the noise floor an effect must
# explain a good part of a noise's worth, not the rest a biased fit leaves (dry friction's
# stick-slip is not reproduced sample by sample, and its output-error fit underestimates it)
MIN_SCORE_FALL = 0.3
UNEXPLAINED_SCORE = 3.0  # a final held-out score above this: a rest noise does not explain
MAX_ROUNDS = 3


class Scale(enum.StrEnum):
    """The noise model a round's verdicts are made in."""

    CURRENT = "current"  # the current model's
    OWN = "own"  # each candidate's own (`comparable_score`)


@dataclass(frozen=True)
class Judgement:
    """A candidate's held-out score on one noise model's scale, and the verdict on it."""

    score: float
    improvement: float  # relative fall against the current model's score
    passes: bool
    note: str = ""
    status: Status = Status.OK


@dataclass(frozen=True)
class LoopCandidate:
    """One effect tried against the current model: judged in the current model's noise
    model, and in its own (`comparable_score`; ``own_fit``, ``own_noise``)."""

    name: str
    fit: LoopFit | None
    in_current: Judgement
    in_own: Judgement
    own_fit: LoopFit | None = None
    own_noise: NoiseModel | None = None

    def judged(self, scale: Scale) -> Judgement:
        """The judgement on the round's scale."""
        return self.in_own if scale == Scale.OWN else self.in_current

    def summarized(self, scale: Scale) -> CandidateSummary:
        """The candidate on the round's scale, in the shared form of both workflows."""
        j = self.judged(scale)
        fit = self.own_fit if scale == Scale.OWN else self.fit
        gap = fit.gap if fit is not None else float("nan")
        verdict = "passes" if j.passes else j.note
        return CandidateSummary(self.name, j.status, j.passes, verdict, gap, j.score, j.improvement)


def _not_fitted(name: str, status: Status, why: str) -> LoopCandidate:
    """A candidate not fitted (the record cannot show it, or its runs failed)."""
    nothing = Judgement(float("nan"), float("nan"), False, why, status)
    return LoopCandidate(name, None, nothing, nothing)


@dataclass(frozen=True)
class LoopRound:
    """The candidates tried against one model, and which of them was added; ``scale``: the
    noise model the verdict was made in (the current one, or their own where none passed)."""

    effects: tuple[str, ...]
    score: float
    ranking: tuple[LoopCandidate, ...]
    added: str | None
    scale: Scale = Scale.CURRENT
    gap: float = float("nan")  # the current model's held-out x_n gap

    def header(self) -> str:
        """What the round tried, on which scale."""
        label = " + ".join(self.effects) or "paper model"
        where = "; judged in their own noise models" if self.scale == Scale.OWN else ""
        return f"candidates added to {label} (held-out score {self.score:.3f}{where})"

    def rows(self) -> list[tuple[str, str, str, str]]:
        """Per candidate: name, score, improvement and verdict, as printed."""
        out = []
        for c in self.ranking:
            j = c.judged(self.scale)
            verdict = "passes" if j.passes else j.note
            if c.fit is None or not np.isfinite(j.score):
                out.append((c.name, "-", "-", verdict))
            else:
                out.append((c.name, f"{j.score:.3f}", f"{j.improvement:+.3f}", verdict))
        return out


@dataclass(frozen=True)
class LoopDiagnosis(DiagnosisResult):
    """What the closed-loop record says the model lacks."""

    workflow: ClassVar[Workflow] = Workflow.CLOSED_LOOP

    missing_effects: list[str]
    baseline: LoopFit
    final: LoopFit
    rounds: list[LoopRound]
    noise: NoiseModel
    parameters: Params
    record: LoopRecord
    start: Params
    ctrl: EmbeddedController
    source: str
    # |x_n/w| of the record and the models (`cabledamp.diagnosis.loop_damping.with_damping`)
    damping: tuple[Damping, ...] = ()

    @property
    def gap_before(self) -> float:
        """Held-out x_n gap of the baseline."""
        return self.baseline.gap

    @property
    def gap_after(self) -> float:
        """Held-out x_n gap of the final model."""
        return self.final.gap

    def rounds_summary(self) -> list[RoundSummary]:
        """The rounds in the shared form, each candidate on its round's scale."""
        return [
            RoundSummary(
                r.effects,
                r.gap,
                r.score,
                r.added,
                tuple(c.summarized(r.scale) for c in r.ranking),
            )
            for r in self.rounds
        ]

    def evidence(self) -> dict[str, Any]:
        """The closed-loop evidence: the loop, scores, gaps per channel, noise floor, rounds."""
        floor = dict(zip(CHANNELS, map(float, self.noise.gap_floor), strict=True))
        return {
            "closed_loop": {
                "sample_time_s": float(self.ctrl.Ts),
                "io_delay_samples": int(self.ctrl.n_delay),
                "score_before": self.baseline.score,
                "score_after": self.final.score,
                "unexplained_above": UNEXPLAINED_SCORE,
                "channel_gaps_before": self.baseline.gaps,
                "channel_gaps_after": self.final.gaps,
                "noise_floor_gaps": floor,
                "rounds": [
                    {
                        "effects": list(r.effects),
                        "score": r.score,
                        "added": r.added,
                        "noise_model": r.scale.value,
                        "candidates": [_candidate_json(c, r.scale) for c in r.ranking],
                    }
                    for r in self.rounds
                ],
                **(
                    {"damping": {d.label: d.as_json() for d in self.damping}}
                    if self.damping
                    else {}
                ),
            },
        }


def _candidate_json(c: LoopCandidate, scale: Scale) -> dict[str, Any]:
    j = c.judged(scale)
    fitted = c.fit is not None and np.isfinite(j.score)
    return {
        "name": c.name,
        "status": j.status.value,
        "score": j.score if fitted else None,
        "improvement": j.improvement if fitted else None,
        "passes": j.passes,
        "note": j.note,
    }


def try_effect(
    sim: LoopSimulator, noise: NoiseModel, current: LoopFit, start: Params, name: str
) -> LoopCandidate:
    """One effect added to the current model, refit with the nominal parameters, judged.

    The effect's starts are scored with the current model's nominal parameters and with the
    parameter file's (a baseline refit can have bent them towards the missing effect); the
    fit its record names (`loop_effects.fit_candidate`) goes on from them."""
    rec = sim.rec
    effects = (*current.effects, name)
    file_nominal = {k: start[k] for k in refit.NOMINAL_FREE}
    try:
        scored = []
        for nominal in ({}, file_nominal):
            for s in loop_starts(name, current.params, rec.fs):
                q = modal_to_physical({**current.params, **nominal, **s})
                scored.append(score_outputs(rec, noise, sim.outputs(q), effects, q))
        fit = fit_candidate(name, sim, noise, scored, start, current.slopes)
        return _judged(sim, name, fit, current, noise)
    except NUMERICAL_ERRORS as err:
        return _not_fitted(name, Status.FAILED, f"failed: {err}")


def comparable_score(fit: LoopFit, own: NoiseModel, current: NoiseModel) -> float:
    """A model's held-out score in its own noise model, comparable with the current model's.

    A model changes how the sensor noise feeds through the loop (a current-loop lag near the
    loop's crossover amplifies it), so each model is scored in its own noise model.  Two of
    them compare as Gaussian likelihoods do: per channel, the mean squared residual over the
    model's noise variance plus the log of that variance over the current model's.  A model
    that only inflates its noise gains nothing; one that explains the record falls towards 1
    plus the log-ratio its real noise takes."""
    log_ratio = np.log(own.residual_rms**2 / current.residual_rms**2)
    per = np.array([fit.channel_scores[c] for c in CHANNELS]) + log_ratio
    return float(np.mean(per))


def _verdict(name: str, fit: LoopFit, value: float, current: LoopFit, fs: float) -> Judgement:
    """Passes on the held-out improvement ``value`` against the current score and on the
    fitted parameters' distinctness."""
    gain = 1.0 - value / current.score
    why = absent_in_loop(name, fit, fs)
    status = Status.ABSENT if why else Status.OK
    if gain < MIN_IMPROVEMENT:
        why = why or f"improves the score by less than {MIN_IMPROVEMENT:.0%}"
    if current.score - value < MIN_SCORE_FALL:
        why = why or f"lowers the score by less than {MIN_SCORE_FALL:g} (noise units)"
    return Judgement(value, gain, not why, why, status)


def _judged(
    sim: LoopSimulator, name: str, fit: LoopFit, current: LoopFit, noise: NoiseModel
) -> LoopCandidate:
    """A fitted candidate judged in the current noise model and in its own."""
    fs = sim.rec.fs
    own_fit, own = _renoised(sim, fit)
    in_own = _verdict(name, own_fit, comparable_score(own_fit, own, noise), current, fs)
    return LoopCandidate(
        name, fit, _verdict(name, fit, fit.score, current, fs), in_own, own_fit, own
    )


def _baseline(sim: LoopSimulator, start: Params, progress: Progress) -> tuple[LoopFit, NoiseModel]:
    progress("closed loop: the nominal parameters refit, the noise model of the record")
    noise = noise_model(sim, start, sim.outputs(start))
    base = fit_loop(sim, noise, start, refit.NOMINAL_FREE, (), start, ftol=BASELINE_FTOL)
    return _renoised(sim, base)


@dataclass(frozen=True)
class _Round:
    """What every candidate of a round needs (sent to the worker processes)."""

    sim: LoopSimulator
    noise: NoiseModel
    current: LoopFit
    start: Params

    def __call__(self, name: str) -> LoopCandidate:
        why = not_tried(name, self.sim, self.current.params)
        if why:
            return _not_fitted(name, Status.NOT_TRIED, why)
        return try_effect(self.sim, self.noise, self.current, self.start, name)


def _renoised(sim: LoopSimulator, fit: LoopFit) -> tuple[LoopFit, NoiseModel]:
    """A model's noise model (the sensor noise through its own loop) and its score in it."""
    noise = noise_model(sim, fit.params, fit.outputs)
    again = score_outputs(sim.rec, noise, fit.outputs, fit.effects, fit.params, fit.free, fit.std)
    return replace(again, slopes=fit.slopes), noise


def _ranked(ranking: list[LoopCandidate], scale: Scale) -> list[LoopCandidate]:
    def key(c: LoopCandidate) -> float:
        gain = c.judged(scale).improvement
        return -gain if np.isfinite(gain) else np.inf

    return sorted(ranking, key=key)


def _verdict_scale(ranking: list[LoopCandidate], current: LoopFit) -> Scale:
    """The current noise model decides; where no candidate passes in it and the current model
    leaves what noise does not explain (above `UNEXPLAINED_SCORE`), each candidate's own does
    (an effect that changes how the noise feeds through the loop is not seen otherwise)."""
    if any(c.in_current.passes for c in ranking) or current.score <= UNEXPLAINED_SCORE:
        return Scale.CURRENT
    return Scale.OWN


def select_loop_effects(
    sim: LoopSimulator,
    noise: NoiseModel,
    base: LoopFit,
    start: Params,
    progress: Progress,
    pool: ProcessPoolExecutor | None = None,
) -> tuple[LoopFit, list[LoopRound], NoiseModel]:
    """Forward selection of the named effects against the closed-loop record; each added
    effect's model gets its own noise model, in which the next round is scored."""
    current, rounds = base, []
    for _ in range(MAX_ROUNDS):
        names = list(untried(current.effects))
        label = " + ".join(current.effects) or "the model"
        progress(f"closed loop: {len(names)} effects tried on {label}")
        job = _Round(sim, noise, current, start)
        tried = list(pool.map(job, names) if pool is not None else map(job, names))
        scale = _verdict_scale(tried, current)
        ranking = _ranked(tried, scale)
        best = next((c for c in ranking if c.judged(scale).passes), None)
        added = best.name if best else None
        rounds.append(
            LoopRound(current.effects, current.score, tuple(ranking), added, scale, current.gap)
        )
        if best is None or best.own_fit is None or best.own_noise is None:
            break
        current, noise = best.own_fit, best.own_noise
    return current, rounds, noise


def diagnose_closed_loop(
    columns: dict[str, np.ndarray],
    start: Params,
    ctrl: EmbeddedController,
    source: str = "<record>",
    progress: Progress = quiet,
    n_blocks: int = 8,
    workers: int | None = None,
) -> LoopDiagnosis:
    """The workflow on a closed-loop record with the controller ``ctrl`` that ran."""
    start = without_effects(start)
    rec = prepare_loop_record(columns, float(ctrl.Ts), source, n_blocks)
    sim = LoopSimulator(ctrl, rec)
    base, noise = _baseline(sim, start, progress)
    with worker_pool(workers) as pool:
        final, rounds, noise = select_loop_effects(sim, noise, base, start, progress, pool)
    missing = [r.added for r in rounds if r.added is not None]
    if final.score > UNEXPLAINED_SCORE:
        missing.append(Missing.UNEXPLAINED.value)
    fitted_only = fitted_only_keys()
    params = {k: v for k, v in final.params.items() if k not in fitted_only}
    return LoopDiagnosis(
        missing_effects=missing,
        baseline=base,
        final=replace(final),
        rounds=rounds,
        noise=noise,
        parameters=params,
        record=rec,
        start=start,
        ctrl=ctrl,
        source=source,
    )
