"""The closed-loop side of the effect records: the strategies an effect's `LoopSpec` names.

Each effect's record (`cabledamp.derivation.effects.Effect.loop`) names its start strategy
(`LOOP_STARTS`), how its best start is refit (`LOOP_FITS`), its test of "indistinguishable
from absent" (`LOOP_TESTS`) and a condition on the record for trying it at all (`LOOP_WHEN`);
the numbers (scanned values, limits) are in the record.  `cabledamp.diagnosis.loop_workflow`
calls `loop_starts`, `fit_candidate`, `absent_in_loop` and `not_tried` and knows no effect.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from cabledamp.core.params import Params
from cabledamp.derivation import effects as named_effects
from cabledamp.derivation.effects import Effect, LoopSpec
from cabledamp.diagnosis import refit
from cabledamp.diagnosis.loop_fit import LoopFit, LoopSimulator, NoiseModel, fit_loop
from cabledamp.diagnosis.loop_fit import score as score_outputs

# closed-loop runs a candidate's fit may take: the nominal keys' slopes come from the model it
# extends, so an iteration costs one run per effect parameter and one for the step
CANDIDATE_RUNS = 40


def record_of(name: str) -> Effect:
    """The record of a named effect."""
    return next(e for e in named_effects.EFFECTS if e.name == name)


def _fitted(name: str) -> tuple[str, ...]:
    return tuple(named_effects.FIT[name].fitted)


def free_keys(name: str) -> tuple[str, ...]:
    """The effect's keys a closed-loop fit frees: its fitted keys and the base ones it frees."""
    spec = named_effects.FIT[name]
    return tuple(spec.fitted) + tuple(spec.also_free)


# --- starting values -----------------------------------------------------------------------


def pair_scan(name: str, spec: LoopSpec, params: Params, fs: float) -> list[Params]:
    """Every ``scan`` value on all fitted keys alike, then each ``scan_alone`` value on one
    key with the others zero (a drive's dry friction alone, say)."""
    keys = _fitted(name)
    alike = [{k: v for k in keys} for v in spec.scan]
    alone = [{k: v, **{o: 0.0 for o in keys if o != k}} for k in keys for v in spec.scan_alone]
    return alike + alone


def shared_scan(name: str, spec: LoopSpec, params: Params, fs: float) -> list[Params]:
    """The ``scan`` values on all fitted keys alike that lie strictly inside ``samples``
    sample periods (a lag or delay shorter than the loop resolves, or longer than it keeps,
    is not tried)."""
    lo, hi = spec.samples
    return [{k: v for k in _fitted(name)} for v in spec.scan if lo / fs < v < hi / fs]


def mode_scan(name: str, spec: LoopSpec, params: Params, fs: float) -> list[Params]:
    """A mode at the tip (fitted as modal mass, frequency, damping ratio): ``n`` frequencies
    log-spaced over its band (`refit.bounds`) up to ``f_max_hz``, a modal mass of
    ``mass_ratio`` times the tip's m, damping ratio ``zeta``."""
    mass, freq, damping = _fitted(name)
    opt = spec.options
    lo, hi = refit.bounds(freq, params, fs)
    grid = np.geomspace(1.05 * lo, min(0.95 * hi, opt["f_max_hz"]), int(opt["n"]))
    return [
        {mass: opt["mass_ratio"] * params["m"], freq: float(f), damping: opt["zeta"]} for f in grid
    ]


def switch_on(name: str, spec: LoopSpec, params: Params, fs: float) -> list[Params]:
    """An effect without parameters: its switch on."""
    switch = record_of(name).switch
    assert switch is not None, name
    return [{switch: 1.0}]


Start = Callable[[str, LoopSpec, Params, float], list[Params]]
LOOP_STARTS: dict[str, Start] = {
    "pair_scan": pair_scan,
    "shared_scan": shared_scan,
    "mode_scan": mode_scan,
    "switch_on": switch_on,
}


def loop_starts(name: str, params: Params, fs: float) -> list[Params]:
    """Starting values of an effect's parameters in closed loop, by its record's strategy."""
    spec = named_effects.LOOP[name]
    return LOOP_STARTS[spec.start](name, spec, params, fs)


# --- "indistinguishable from absent" -------------------------------------------------------


def below_samples(name: str, spec: LoopSpec, p: Params, fs: float) -> str:
    """Every fitted time constant or delay below ``limit`` sample periods."""
    if max(p[k] for k in _fitted(name)) < spec.limit / fs:
        return "below half a sample" if spec.limit == 0.5 else f"below {spec.limit:g} samples"
    return ""


def torque_below(name: str, spec: LoopSpec, p: Params, fs: float) -> str:
    """Every fitted torque below ``limit`` (N m)."""
    if max(p[k] for k in _fitted(name)) < spec.limit:
        return f"below {spec.limit * 1e3:g} mN m"
    return ""


def modal_mass_in_band(name: str, spec: LoopSpec, p: Params, fs: float) -> str:
    """A mode without modal mass (within twice its lower bound) or at the top of its band.
    (Its standard errors are reported, not tested: a second mode's mass trades against the
    tip's, which widens its error while the held-out score still tells the mode apart.)"""
    mass, freq = _fitted(name)[:2]
    hi = refit.bounds(freq, p, fs)[1]
    if p[mass] <= 2 * refit.bounds(mass, p, fs)[0] or p[freq] >= 0.95 * hi:
        return "no modal mass inside the band"
    return ""


def never(name: str, spec: LoopSpec, p: Params, fs: float) -> str:
    """No parameter to be absent (a switched effect): never."""
    return ""


Test = Callable[[str, LoopSpec, Params, float], str]
LOOP_TESTS: dict[str, Test] = {
    "below_samples": below_samples,
    "torque_below": torque_below,
    "modal_mass_in_band": modal_mass_in_band,
    "never": never,
}


def absent_in_loop(name: str, fit: LoopFit, fs: float) -> str:
    """Why a fitted effect is indistinguishable from absent ("" when it is not), by the test
    its record names."""
    spec = named_effects.LOOP[name]
    return LOOP_TESTS[spec.absent](name, spec, fit.params, fs)


# --- whether the record can show the effect at all -----------------------------------------


def cables_near_slack(sim: LoopSimulator, params: Params, limit: float) -> str:
    """The model's cables come within ``limit`` of their preload (the mean tension over the
    first 0.3 s) of slackening in this record's loop; else why not."""
    forces = sim.tensions(params)
    pre = float(np.mean(forces[: max(1, int(0.3 * sim.rec.fs))]))
    return "" if forces.min() < limit * pre else "the cables stay taut"


When = Callable[[LoopSimulator, Params, float], str]
LOOP_WHEN: dict[str, When] = {"cables_near_slack": cables_near_slack}


def not_tried(name: str, sim: LoopSimulator, params: Params) -> str:
    """Why the effect is not tried on this record ("" when it is), by its record's condition."""
    spec = named_effects.LOOP[name]
    return LOOP_WHEN[spec.when](sim, params, spec.when_limit) if spec.when else ""


# --- refitting the best start --------------------------------------------------------------


def _score(fit: LoopFit) -> float:
    return fit.score


def least_squares(
    name: str,
    sim: LoopSimulator,
    noise: NoiseModel,
    scored: list[LoopFit],
    start: Params,
    reuse: dict[str, np.ndarray],
) -> LoopFit:
    """The best start refit with the nominal parameters (`fit_loop`); the start itself, with
    the fit's errors, where it held out better."""
    first = min(scored, key=_score)
    free = free_keys(name) + refit.NOMINAL_FREE
    fit = fit_loop(
        sim, noise, first.params, free, first.effects, start, CANDIDATE_RUNS, reuse=reuse
    )
    if fit.score > first.score:
        fit = replace(first, free=fit.free, std=fit.std, slopes=fit.slopes)
    return fit


def _families(name: str, scored: list[LoopFit]) -> list[LoopFit]:
    """The best-scoring start with the effect on all its keys, and the best on some alone."""
    keys = _fitted(name)

    def alone(fit: LoopFit) -> bool:
        return min(fit.params[k] for k in keys) == 0.0

    return [min((f for f in scored if alone(f) == one), key=_score) for one in (False, True)]


def profile(
    name: str,
    sim: LoopSimulator,
    noise: NoiseModel,
    scored: list[LoopFit],
    start: Params,
    reuse: dict[str, np.ndarray],
) -> LoopFit:
    """An effect not smooth in its parameters (dry friction's torque), from the best start
    of each family (`_families`): the nominal keys refit with the effect's held, then each
    of its keys refined on the record's ``refine`` factors; the best of the families."""
    spec = named_effects.LOOP[name]
    keys = _fitted(name)
    fits = []
    for first in _families(name, scored):
        fit = fit_loop(
            sim,
            noise,
            first.params,
            refit.NOMINAL_FREE,
            first.effects,
            start,
            CANDIDATE_RUNS,
            reuse=reuse,
        )
        best = fit if fit.score <= first.score else first
        for key in keys:
            for factor in spec.refine:
                q = {**best.params, key: best.params[key] * factor}
                trial = score_outputs(sim.rec, noise, sim.outputs(q), first.effects, q)
                if trial.score < best.score:
                    best = trial
        fits.append(replace(best, free=(*keys, *refit.NOMINAL_FREE), std=fit.std))
    return min(fits, key=_score)


Fitter = Callable[
    [str, LoopSimulator, NoiseModel, list[LoopFit], Params, dict[str, np.ndarray]], LoopFit
]
LOOP_FITS: dict[str, Fitter] = {"refit": least_squares, "profile": profile}


def fit_candidate(
    name: str,
    sim: LoopSimulator,
    noise: NoiseModel,
    scored: list[LoopFit],
    start: Params,
    reuse: dict[str, np.ndarray],
) -> LoopFit:
    """The candidate's fit from its scored starts, by the method its record names."""
    return LOOP_FITS[named_effects.LOOP[name].fit](name, sim, noise, scored, start, reuse)
