"""The discrepancy workflow on a closed-loop record: the controller that ran, in the model's loop.

For the Sec. 4 test (the embedded controller running, a shaker force at the tip) the model is
run in closed loop with that controller from the measured force (`loop_fit.LoopSimulator`), and
every sensor channel is compared in its own noise units (`loop_fit.noise_model`: the sensor
noise fed back through the loop), so a model without error scores about 1.

1. Baseline: the nominal parameters the record identifies (``refit.NOMINAL_FREE``) refit in
   closed loop; the noise model is formed again with the refit model.
2. Candidates: each named effect added to the current model, started from a scan of its
   parameter (`closed_loop_starts`), refit together with the nominal parameters (in worker
   processes, `candidates.workers`; dry friction, not smooth in its torque, by a profile),
   and judged in the current model's noise model.  It passes when its held-out score falls
   by at least `MIN_IMPROVEMENT` of the current one and by `MIN_SCORE_FALL`, and its
   parameters are distinguishable from absent (`_distinct`).  Where none passes and the
   current model leaves more than noise (`UNEXPLAINED_SCORE`), each is judged in its own
   noise model instead (`comparable_score`): an effect that changes how the noise feeds
   through the loop, as a lag near the crossover does, is seen only there.  ``cable_slack``
   is tested only where the model's cables come within `SLACK_MARGIN` of slackening: the
   controller keeps them taut.
3. Forward selection: the best passing effect is added and the rest tested again with it,
   for at most `MAX_ROUNDS` rounds.  A final score above `UNEXPLAINED_SCORE` ends the list
   with "unexplained".
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from cabledamp.control.embedded import EmbeddedController
from cabledamp.core.params import Params
from cabledamp.derivation.effects import EFFECT_KEYS, EFFECT_NAMES, EFFECTS
from cabledamp.diagnosis import refit
from cabledamp.diagnosis.candidates import worker_pool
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

MIN_IMPROVEMENT = 0.10  # least relative fall of the held-out score that names an effect
# and least absolute fall, in units of the record's noise: near the noise floor an effect must
# explain a good part of a noise's worth, not the rest a biased fit leaves (dry friction's
# stick-slip is not reproduced sample by sample, and its output-error fit underestimates it)
MIN_SCORE_FALL = 0.3
TAUT = "the cables stay taut"
MIN_TORQUE = 2e-3  # N m: a dry-friction torque below this counts as absent
FRICTION_REFINE = (0.6, 0.8, 1.25, 1.6)  # each drive's torque tried at these factors
# a drive's friction alone can explain a record that the same torque on both drives spoils
ONE_DRIVE_TORQUES = (3e-3, 7e-3, 1.5e-2, 3e-2)  # N m
UNEXPLAINED_SCORE = 3.0  # a final held-out score above this: a rest noise does not explain
MAX_ROUNDS = 3
SLACK_MARGIN = 0.1  # cable_slack tested where a tension falls below this share of the preload
# closed-loop runs a candidate's fit may take: the nominal keys' slopes come from the model it
# extends, so an iteration costs one run per effect parameter and one for the step
CANDIDATE_RUNS = 40

Progress = Callable[[str], None]


def closed_loop_starts(name: str, start: Params, fs: float) -> list[Params]:
    """Starting values of an effect's parameters (a scan where the family is a continuum)."""
    if name == "coulomb_friction":  # on both drives alike, and on one drive alone
        both = [{"tau_c1": v, "tau_c2": v} for v in (2e-3, 4e-3, 7e-3, 1e-2, 1.5e-2, 2e-2, 3e-2)]
        one = [
            {k: v, o: 0.0}
            for k, o in (("tau_c1", "tau_c2"), ("tau_c2", "tau_c1"))
            for v in ONE_DRIVE_TORQUES
        ]
        return both + one
    if name == "actuator_lag":
        return [{"T_a1": v, "T_a2": v} for v in (1e-3, 2e-3, 4e-3, 8e-3) if v > 0.6 / fs]
    if name == "measurement_delay":
        return [{"tau_d": v} for v in (1e-3, 2e-3, 4e-3, 8e-3, 16e-3) if v < 24 / fs]
    if name == "second_beam_mode":
        lo, hi = refit.bounds("f_2", start, fs)
        return [
            {"m_2": 0.1 * start["m"], "f_2": float(f), "zeta_2": 0.03}
            for f in np.geomspace(1.05 * lo, min(0.95 * hi, 150.0), 5)
        ]
    return [{"cable_slack": 1.0}]


def _free(name: str) -> tuple[str, ...]:
    spec = next(e.fit for e in EFFECTS if e.name == name)
    return tuple(spec.fitted) + tuple(spec.also_free)


@dataclass(frozen=True)
class Judgement:
    """A candidate's held-out score on one noise model's scale, and the verdict on it."""

    score: float
    improvement: float  # relative fall against the current model's score
    passes: bool
    note: str = ""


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

    def judged(self, scale: str) -> Judgement:
        """The judgement on the round's scale ("current" or "own")."""
        return self.in_own if scale == "own" else self.in_current


def _not_fitted(name: str, why: str) -> LoopCandidate:
    """A candidate not fitted (the cables stay taut, or its runs failed), on either scale."""
    nothing = Judgement(float("nan"), float("nan"), False, why)
    return LoopCandidate(name, None, nothing, nothing)


@dataclass(frozen=True)
class LoopRound:
    """The candidates tried against one model, and which of them was added; ``scale``: the
    noise model the verdict was made in ("current", or "own" where none passed in it)."""

    effects: tuple[str, ...]
    score: float
    ranking: tuple[LoopCandidate, ...]
    added: str | None
    scale: str = "current"

    def header(self) -> str:
        """What the round tried, on which scale."""
        label = " + ".join(self.effects) or "paper model"
        where = "; judged in their own noise models" if self.scale == "own" else ""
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
class LoopDiagnosis:
    """What the closed-loop record says the model lacks."""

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

    @property
    def gap_before(self) -> float:
        """Held-out x_n gap of the baseline."""
        return self.baseline.gap

    @property
    def gap_after(self) -> float:
        """Held-out x_n gap of the final model."""
        return self.final.gap

    def as_json(self) -> dict[str, Any]:
        """The ``--json`` result: the diagnose keys, and the closed-loop evidence."""
        floor = dict(zip(CHANNELS, map(float, self.noise.gap_floor), strict=True))
        return {
            "missing_effect": self.missing_effects[0] if self.missing_effects else "none",
            "missing_effects": list(self.missing_effects),
            "gap_before": self.gap_before,
            "gap_after": self.gap_after,
            "parameters": dict(self.parameters),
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
                        "noise_model": r.scale,
                        "candidates": [_candidate_json(c, r.scale) for c in r.ranking],
                    }
                    for r in self.rounds
                ],
            },
        }


def _candidate_json(c: LoopCandidate, scale: str) -> dict[str, Any]:
    j = c.judged(scale)
    fitted = c.fit is not None and np.isfinite(j.score)
    return {
        "name": c.name,
        "score": j.score if fitted else None,
        "improvement": j.improvement if fitted else None,
        "passes": j.passes,
        "note": j.note,
    }


def _distinct(name: str, fit: LoopFit, fs: float) -> str:
    """Why a fitted effect is indistinguishable from absent ("" when it is not): a lag or a
    delay below half a sample, a friction torque below `MIN_TORQUE`, a second mode without
    mass or at the edge of its band.  (Its parameters' standard errors are reported, not
    tested: a second mode's mass trades against the tip's, which widens its error while the
    held-out score still tells the mode apart.)"""
    p = fit.params
    if name in ("actuator_lag", "measurement_delay"):
        keys = EFFECT_KEYS[name]
        if max(p[k] for k in keys) < 0.5 / fs:
            return "below half a sample"
    if name == "coulomb_friction" and max(p["tau_c1"], p["tau_c2"]) < MIN_TORQUE:
        return f"below {MIN_TORQUE * 1e3:g} mN m"
    if name == "second_beam_mode":
        hi = refit.bounds("f_2", p, fs)[1]
        if p["m_2"] <= 2 * refit.bounds("m_2", p, fs)[0] or p["f_2"] >= 0.95 * hi:
            return "no modal mass inside the band"
    return ""


def _profile_friction(
    sim: LoopSimulator, noise: NoiseModel, first: LoopFit, start: Params, reuse: dict
) -> LoopFit:
    """Dry friction, whose torque is not smooth in the fit's parameters: the nominal keys refit
    with the best torques of the scan held, then each drive's torque refined on a grid."""
    rec, effects = sim.rec, first.effects
    fit = fit_loop(
        sim, noise, first.params, refit.NOMINAL_FREE, effects, start, CANDIDATE_RUNS, reuse=reuse
    )
    best = fit if fit.score <= first.score else first
    for key in ("tau_c1", "tau_c2"):
        for factor in FRICTION_REFINE:
            q = {**best.params, key: best.params[key] * factor}
            trial = score_outputs(rec, noise, sim.outputs(q), effects, q)
            if trial.score < best.score:
                best = trial
    return replace(best, free=("tau_c1", "tau_c2", *refit.NOMINAL_FREE), std=fit.std)


def _slack_possible(sim: LoopSimulator, params: Params) -> bool:
    """Whether the model's cables come near slackening in this record's loop."""
    forces = sim.tensions(params)
    pre = float(np.mean(forces[: max(1, int(0.3 * sim.rec.fs))]))
    return bool(forces.min() < SLACK_MARGIN * pre)


def try_effect(
    sim: LoopSimulator, noise: NoiseModel, current: LoopFit, start: Params, name: str
) -> LoopCandidate:
    """One effect added to the current model, refit with the nominal parameters, judged.

    The effect's starts are scored with the current model's nominal parameters and with the
    parameter file's (a baseline refit can have bent them towards the missing effect); the
    best start is refit together with the nominal parameters."""
    rec = sim.rec
    effects = (*current.effects, name)
    file_nominal = {k: start[k] for k in refit.NOMINAL_FREE}
    try:
        scored = []
        for nominal in ({}, file_nominal):
            for s in closed_loop_starts(name, current.params, rec.fs):
                q = modal_to_physical({**current.params, **nominal, **s})
                scored.append(score_outputs(rec, noise, sim.outputs(q), effects, q))
        first = min(scored, key=_score)
        if name == "coulomb_friction":  # not convex: the best start of each family profiled
            fits = [
                _profile_friction(sim, noise, best, start, current.slopes)
                for best in _friction_families(scored)
            ]
            return _judged(sim, name, min(fits, key=_score), current, noise)
        free = () if name == "cable_slack" else _free(name)
        fit = fit_loop(
            sim,
            noise,
            first.params,
            free + refit.NOMINAL_FREE,
            effects,
            start,
            CANDIDATE_RUNS,
            reuse=current.slopes,
        )
        if fit.score > first.score:  # the start held out better: keep it, with the fit's errors
            fit = replace(first, free=fit.free, std=fit.std, slopes=fit.slopes)
        return _judged(sim, name, fit, current, noise)
    except NUMERICAL_ERRORS as err:
        return _not_fitted(name, f"failed: {err}")


def _score(fit: LoopFit) -> float:
    return fit.score


def _friction_families(scored: list[LoopFit]) -> list[LoopFit]:
    """The best-scoring start with friction on both drives, and the best on one drive alone."""

    def alone(fit: LoopFit) -> bool:
        return min(fit.params["tau_c1"], fit.params["tau_c2"]) == 0.0

    return [min((f for f in scored if alone(f) == one), key=_score) for one in (False, True)]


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
    why = "" if name == "cable_slack" else _distinct(name, fit, fs)
    if gain < MIN_IMPROVEMENT:
        why = why or f"improves the score by less than {MIN_IMPROVEMENT:.0%}"
    if current.score - value < MIN_SCORE_FALL:
        why = why or f"lowers the score by less than {MIN_SCORE_FALL:g} (noise units)"
    return Judgement(value, gain, not why, why)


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
        if name == "cable_slack" and not _slack_possible(self.sim, self.current.params):
            return _not_fitted(name, TAUT)
        return try_effect(self.sim, self.noise, self.current, self.start, name)


def _renoised(sim: LoopSimulator, fit: LoopFit) -> tuple[LoopFit, NoiseModel]:
    """A model's noise model (the sensor noise through its own loop) and its score in it."""
    noise = noise_model(sim, fit.params, fit.outputs)
    again = score_outputs(sim.rec, noise, fit.outputs, fit.effects, fit.params, fit.free, fit.std)
    return replace(again, slopes=fit.slopes), noise


def _ranked(ranking: list[LoopCandidate], scale: str) -> list[LoopCandidate]:
    def key(c: LoopCandidate) -> float:
        gain = c.judged(scale).improvement
        return -gain if np.isfinite(gain) else np.inf

    return sorted(ranking, key=key)


def _verdict_scale(ranking: list[LoopCandidate], current: LoopFit) -> str:
    """The current noise model decides; where no candidate passes in it and the current model
    leaves what noise does not explain (above `UNEXPLAINED_SCORE`), each candidate's own does
    (an effect that changes how the noise feeds through the loop is not seen otherwise)."""
    if any(c.in_current.passes for c in ranking) or current.score <= UNEXPLAINED_SCORE:
        return "current"
    return "own"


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
        names = [e for e in EFFECT_NAMES if e not in current.effects]
        label = " + ".join(current.effects) or "the model"
        progress(f"closed loop: {len(names)} effects tried on {label}")
        job = _Round(sim, noise, current, start)
        tried = list(pool.map(job, names) if pool is not None else map(job, names))
        scale = _verdict_scale(tried, current)
        ranking = _ranked(tried, scale)
        best = next((c for c in ranking if c.judged(scale).passes), None)
        added = best.name if best else None
        rounds.append(LoopRound(current.effects, current.score, tuple(ranking), added, scale))
        if best is None or best.own_fit is None or best.own_noise is None:
            break
        current, noise = best.own_fit, best.own_noise
    return current, rounds, noise


def diagnose_closed_loop(
    columns: dict[str, np.ndarray],
    start: Params,
    ctrl: EmbeddedController,
    source: str = "<record>",
    progress: Progress = lambda _msg: None,
    n_blocks: int = 8,
    workers: int | None = None,
) -> LoopDiagnosis:
    """The workflow on a closed-loop record with the controller ``ctrl`` that ran."""
    start = {k: v for k, v in start.items() if not any(k in ks for ks in EFFECT_KEYS.values())}
    rec = prepare_loop_record(columns, float(ctrl.Ts), source, n_blocks)
    sim = LoopSimulator(ctrl, rec)
    base, noise = _baseline(sim, start, progress)
    with worker_pool(workers) as pool:
        final, rounds, noise = select_loop_effects(sim, noise, base, start, progress, pool)
    missing = [r.added for r in rounds if r.added is not None]
    if final.score > UNEXPLAINED_SCORE:
        missing.append("unexplained")
    params = {k: v for k, v in final.params.items() if k not in ("f_2", "zeta_2")}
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
