"""Every name an effect record refers to resolves: its start strategy, its absence test, the keys
its fit speaks of, the states it adds."""

from __future__ import annotations

import inspect

import pytest

from cabledamp.core.params import PARAMETER_NAMES
from cabledamp.derivation.effects import EFFECTS, Effect
from cabledamp.derivation.model import paper_model
from cabledamp.diagnosis import absence, starts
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
