"""Every name an effect record refers to resolves: its start strategies and absence tests in both
workflows, its closed-loop fit and condition, the keys its fit speaks of, the states it adds."""

from __future__ import annotations

import inspect

import pytest

from cabledamp.core.params import PARAMETER_NAMES
from cabledamp.derivation.effects import EFFECTS, Effect
from cabledamp.derivation.model import paper_model
from cabledamp.diagnosis import absence, loop_effects, starts
from cabledamp.diagnosis.outputs import MODAL_KEYS

IDS = [e.name for e in EFFECTS]


def _fitted_names(effect: Effect) -> set[str]:
    """The keys a refit of the effect may hold: its parameter-file keys, or the modal form."""
    return set(effect.key_names) | set(MODAL_KEYS if "m_2" in effect.key_names else ())


@pytest.mark.parametrize("effect", EFFECTS, ids=IDS)
def test_the_start_strategy_and_the_absence_test_resolve(effect: Effect) -> None:
    start = starts.STARTS.get(effect.fit.start)
    assert callable(start), f"{effect.name}: no start strategy '{effect.fit.start}'"
    assert len(inspect.signature(start).parameters) == 1, effect.fit.start
    test = absence.TESTS.get(effect.fit.absent)
    assert callable(test), f"{effect.name}: no absence test '{effect.fit.absent}'"
    assert len(inspect.signature(test).parameters) == 2, effect.fit.absent


@pytest.mark.parametrize("effect", EFFECTS, ids=IDS)
def test_the_closed_loop_strategies_resolve(effect: Effect) -> None:
    loop = effect.loop
    assert callable(loop_effects.LOOP_STARTS.get(loop.start)), (effect.name, loop.start)
    assert callable(loop_effects.LOOP_TESTS.get(loop.absent)), (effect.name, loop.absent)
    assert callable(loop_effects.LOOP_FITS.get(loop.fit)), (effect.name, loop.fit)
    if loop.when:
        assert callable(loop_effects.LOOP_WHEN.get(loop.when)), (effect.name, loop.when)
    assert loop.samples[0] < loop.samples[1], effect.name


@pytest.mark.parametrize("effect", EFFECTS, ids=IDS)
def test_the_closed_loop_starts_set_the_effects_keys(effect: Effect) -> None:
    """Every closed-loop start is a non-empty list of values of the effect's fitted keys (or
    its switch), inside the ranges its record gives, at the paper's 1 kHz."""
    from cabledamp.derivation.parameters import load_params
    from cabledamp.diagnosis import refit

    params = load_params()
    got = loop_effects.loop_starts(effect.name, params, 1000.0)
    assert got, effect.name
    allowed = set(effect.fit.fitted) | ({effect.switch} if effect.switch else set())
    for start in got:
        assert set(start) and set(start) <= allowed, (effect.name, start)
        for key, value in start.items():
            if key in effect.fit.fitted and value != 0.0:
                lo, hi = refit.bounds(key, {**params, **start}, 1000.0)
                assert lo <= value <= hi, (effect.name, key, value, lo, hi)


@pytest.mark.parametrize("effect", EFFECTS, ids=IDS)
def test_the_fit_names_keys_of_the_effect_or_of_the_base_model(effect: Effect) -> None:
    spec = effect.fit
    assert set(spec.fitted) <= _fitted_names(effect), (effect.name, spec.fitted)
    ranged = (spec.lower, spec.upper, spec.lower_samples, spec.frequency_span, spec.scale)
    for table in ranged:
        assert set(table) <= set(spec.fitted), (effect.name, sorted(table))
    if spec.per_drive is not None:
        assert set(spec.per_drive) <= set(spec.fitted), effect.name
    assert set(spec.also_free) <= set(PARAMETER_NAMES), effect.name
    assert 0.0 < spec.threshold < 1.0, effect.name


@pytest.mark.parametrize("effect", EFFECTS, ids=IDS)
def test_the_switch_and_the_states_are_the_effects_own(effect: Effect) -> None:
    if effect.switch is not None:
        assert effect.switch in effect.key_names, effect.name
    model = effect.apply(paper_model())
    states = {str(x) for x in model.states}
    assert set(effect.states) <= states, (effect.name, sorted(states))
    params = {str(p) for p in model.params}
    assert set(effect.key_names) - {effect.switch} <= params, (effect.name, sorted(params))
