"""One effect record reaches both discrepancy workflows: a record added to the registry (with its
model terms) is a candidate of the open-loop and of the closed-loop diagnosis, started, refit
and judged as its record says, and named when a record holds it; nothing else is written for it.

The effect is a viscous damping of the beam tip, -b_t xd_n in the x_n equation of Eq. (1), some
fifty times the beam's own b: a clear effect, which the named effects do not explain (a much
smaller one the closed loop's refit of the cables' damping b_L takes up).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from cabledamp.core.params import Key
from cabledamp.derivation import effects as fx
from cabledamp.derivation import symbols as s
from cabledamp.derivation.effects import Effect, FitSpec, LoopSpec
from cabledamp.derivation.model import Model, Term
from cabledamp.derivation.parameters import load_params

ROOT = Path(__file__).resolve().parents[1]
b_t = sp.Symbol("b_t", real=True)
TRUE_B_T = 30.0  # N s/m; the beam's b is 0.63


def tip_damping(model: Model) -> Model:
    """A viscous force -b_t xd_n on the beam tip."""
    terms = model.terms + (Term("tip_damping", s.x_n, -b_t * s.xd_n),)
    return model.with_changes(terms=terms, params=model.params + (b_t,))


DUMMY = Effect(
    "tip_damping",
    (Key("b_t", "N s/m", "tip_damping: viscous damping of the beam tip", "nonnegative"),),
    tip_damping,
    FitSpec(
        ("b_t",),
        start="value_scan",
        absent="any_significant",
        threshold=0.06,
        family="one structure, 1 linear parameter",
        quantity="tip damping",
        lower={"b_t": 0.0},
        scale={"b_t": 1.0},
        scan=(3.0, 10.0, 30.0),
    ),
    LoopSpec(start="shared_scan", absent="never", scan=(3.0, 10.0, 30.0)),
)


@pytest.fixture
def registered(monkeypatch: pytest.MonkeyPatch) -> Effect:
    """The registry with the dummy record added last (the tables built from `EFFECTS`)."""
    monkeypatch.setattr(fx, "EFFECTS", (*fx.EFFECTS, DUMMY))
    monkeypatch.setattr(fx, "EFFECT_NAMES", (*fx.EFFECT_NAMES, DUMMY.name))
    monkeypatch.setitem(fx.EFFECT_KEYS, DUMMY.name, DUMMY.key_names)
    monkeypatch.setitem(fx.APPLY, DUMMY.name, DUMMY.apply)
    monkeypatch.setitem(fx.FIT, DUMMY.name, DUMMY.fit)
    monkeypatch.setitem(fx.LOOP, DUMMY.name, DUMMY.loop)
    return DUMMY


def test_the_record_switches_the_effect_on_and_is_a_candidate_of_both(registered) -> None:
    from cabledamp.diagnosis.common import untried
    from cabledamp.diagnosis.loop_effects import loop_starts

    params = {**load_params(), "b_t": 1.0}
    assert fx.active_effects(params) == ("tip_damping",)
    assert untried(()) == (*fx.EFFECT_NAMES[:-1], "tip_damping")
    assert loop_starts("tip_damping", params, 1000.0) == [{"b_t": v} for v in (3.0, 10.0, 30.0)]
    rates = fx.build_model(params).rates()
    extra = rates[s.xd_n] - fx.build_model(load_params()).rates()[s.xd_n]
    assert sp.simplify(extra + b_t * s.xd_n / s.m) == 0


@pytest.mark.slow
def test_the_open_loop_workflow_names_the_new_effect(registered) -> None:
    from cabledamp.diagnosis.workflow import diagnose
    from cabledamp.numerics.experiments import preload_currents, sweep_experiment

    params = {**load_params(), "b_t": TRUE_B_T}
    i_pre = preload_currents(params)
    cols = sweep_experiment(params, 1, duration=8.0, amplitude=abs(i_pre[0]), seed=77)
    diag = diagnose(cols, load_params(), workers=1)
    assert diag.missing_effects == ["tip_damping"], diag.missing_effects
    assert {c.name for c in diag.ranking} == set(fx.EFFECT_NAMES)
    assert diag.parameters["b_t"] == pytest.approx(TRUE_B_T, rel=0.2)
    first = diag.rounds_summary()[0]
    assert first.added == "tip_damping" and first.candidates[0].name == "tip_damping"


@pytest.mark.slow
def test_the_closed_loop_workflow_names_the_new_effect(registered) -> None:
    from cabledamp.control.embedded import design_embedded_controller
    from cabledamp.control.shaker import ShakerTest, shaker_experiment
    from cabledamp.diagnosis.loop_workflow import diagnose_closed_loop

    p = dict(load_params(ROOT / "generated" / "parameters.toml"))
    ctrl = design_embedded_controller(p)
    cols = shaker_experiment({**p, "b_t": TRUE_B_T}, ctrl, ShakerTest(duration=12.0), seed=3)
    diag = diagnose_closed_loop(cols, p, ctrl, workers=1)
    assert diag.missing_effects == ["tip_damping"], diag.missing_effects
    tried = {c.name for c in diag.rounds[0].ranking}
    assert tried == set(fx.EFFECT_NAMES)
    assert diag.parameters["b_t"] == pytest.approx(TRUE_B_T, rel=0.2)
    assert np.isfinite(diag.final.score) and diag.final.score < diag.baseline.score
