"""The output-error refit of the discrepancy workflow: least squares on a simulated record."""

from __future__ import annotations

import numpy as np
import pytest

from cabledamp.diagnosis import record, refit
from cabledamp.numerics.experiments import sweep_experiment
from cabledamp.numerics.simulate import preload_currents

EFFECTS = ("actuator_lag",)
GROUPS = tuple((k,) for k in refit.NOMINAL_FREE) + (("T_a1", "T_a2"),)
# two fits along the same path agree to this relative tolerance (bit for bit with one BLAS
# thread on one machine; the margin is for a BLAS whose rounding varies between calls), while
# neighbouring points of a path differ by a step's gain, which the test checks is far larger
SAME_PATH = 1e-9


@pytest.fixture(scope="module")
def stand():
    """A clean 4 s sweep of a stand with a 2 ms current-loop lag, and a start off by 10-30 %
    whose lag lies below its bound (0.6 sample periods)."""
    from cabledamp.derivation.parameters import load_params

    truth = dict(load_params())
    truth.update({"T_a1": 2e-3, "T_a2": 2e-3})
    i_pre = preload_currents(truth)
    cols = sweep_experiment(truth, 1, duration=4.0, amplitude=0.6 * abs(i_pre[0]), noise=0.0)
    data = record.prepare(cols, n_blocks=4)
    start = dict(truth)
    for key, factor in (("k_L", 1.2), ("b_L", 0.7), ("I_1", 1.1), ("k_t1", 0.9)):
        start[key] *= factor
    start.update({"T_a1": 1e-4, "T_a2": 1e-4})
    weights = 1.0 / np.std(data.y[data.train], axis=0)
    return truth, data, start, weights


def _counted(monkeypatch) -> list[tuple[bool, tuple[float, ...]]]:
    """Every simulation of the refit: (with sensitivities, the fitted values)."""
    calls: list[tuple[bool, tuple[float, ...]]] = []
    original = refit.simulate_outputs

    def counting(effects, params, data, groups=()):
        calls.append((bool(groups), tuple(params[g[0]] for g in GROUPS)))
        return original(effects, params, data, groups)

    monkeypatch.setattr(refit, "simulate_outputs", counting)
    return calls


def test_refit_finds_the_stand_within_its_budget(stand, monkeypatch) -> None:
    """From a start outside the bounds: the stand's parameters again within the budget of
    Jacobians (iterations), a sensitivity simulation for a Jacobian and not for each trial
    point, no point simulated twice the same way, trial points within the budget, finite
    standard errors that cover the error.  The counts are bounds: rounding on another CPU may
    add or save an iteration, or let the trust region shrink until a trial step rounds to
    nothing (least_squares then asks for the point it is at once more: not simulated again)."""
    truth, data, start, weights = stand
    calls = _counted(monkeypatch)
    fit = refit.output_error_fit(EFFECTS, start, data, GROUPS, weights, max_iter=10, tol=1e-6)
    sens = [x for with_sens, x in calls if with_sens]
    plain = [x for with_sens, x in calls if not with_sens]
    assert 1 < fit.iterations <= 10
    assert 1 <= len(sens) <= 10 and abs(len(sens) - fit.iterations) <= 1
    assert len(set(sens)) == len(sens) and len(set(plain)) == len(plain)
    assert len(plain) <= refit.TRIALS * 10
    lo, _ = refit.bounds("T_a1", start, data.fs)
    assert sens[0][-1] >= lo  # the start clipped into the bounds
    for key in ("k_L", "b_L", "I_1", "k_t1", "T_a1"):
        assert fit.params[key] == pytest.approx(truth[key], rel=0.02), key
        assert np.isfinite(fit.std[key]) and fit.std[key] > 0, key
    assert fit.params["T_a1"] == fit.params["T_a2"]  # one group, one value


def test_a_trial_step_that_rounds_to_nothing_is_not_simulated(stand, monkeypatch) -> None:
    """Where the trust region has shrunk below the parameters' resolution, x + step == x and
    least_squares asks for the point it is at again: its residual is handed back without a
    simulation, also after another trial point was simulated in between."""
    _, data, start, weights = stand
    groups = tuple((k,) for k in refit.NOMINAL_FREE)
    stops = refit._Stops(max_iter=2, tol=1e-6, early_stop=0.0, reference=None)
    fit = refit._Refit((), start, data, groups, weights, stops)
    x0 = np.array([start[g[0]] for g in groups], float)
    calls = _counted(monkeypatch)
    fit.begin(x0)
    at_start = fit.residuals(x0.copy())
    worse = x0.copy()
    worse[0] *= 1.5  # k_L, already 20 % above the stand's: a trial point that is rejected
    fit.residuals(worse)
    assert fit.current is not None and np.array_equal(fit.current.x, x0)
    again = fit.residuals(x0.copy())
    assert [with_sens for with_sens, _ in calls] == [True, False]
    np.testing.assert_array_equal(again, at_start)


def test_refit_stops_on_its_rules(stand, monkeypatch) -> None:
    """The paper's model on the lagging stand (it cannot fit it): ``max_iter`` only cuts the
    same path short, one sensitivity simulation at one iteration; the fit ends on a step that
    gains less than ``tol``; against a reference cost it cannot reach, at the first step after
    the first that gains less than 10 %; a reference above every cost changes nothing."""
    _, data, start, weights = stand
    groups = tuple((k,) for k in refit.NOMINAL_FREE)
    calls = _counted(monkeypatch)
    one = refit.output_error_fit((), start, data, groups, weights, max_iter=1)
    assert one.iterations == 1 and sum(s for s, _ in calls) == 1
    cuts = [refit.output_error_fit((), start, data, groups, weights, max_iter=k) for k in (2, 3)]
    free = refit.output_error_fit((), start, data, groups, weights, max_iter=20)
    assert free.converged and 3 < free.iterations < 20
    path = [one.cost] + [f.cost for f in cuts]
    assert all(b < a for a, b in zip(path[:-1], path[1:], strict=True))
    assert path[-1] > free.cost
    costs = [
        refit.output_error_fit((), start, data, groups, weights, max_iter=k).cost
        for k in range(4, free.iterations + 1)
    ]
    costs = path + costs
    assert costs[-1] == pytest.approx(free.cost, rel=SAME_PATH)
    gains = [(a - b) / a for a, b in zip(costs[:-1], costs[1:], strict=True)]
    assert gains[-1] < 3e-3 and all(g >= 3e-3 for g in gains[:-1])
    assert min(gains) > 1e3 * SAME_PATH  # the tolerance tells the path's points apart
    expected = next(k for k, g in enumerate(gains, start=2) if g < 0.1)
    assert expected < free.iterations
    hopeless = refit.output_error_fit(
        (), start, data, groups, weights, max_iter=20, reference=1e-6 * free.cost
    )
    assert hopeless.iterations == expected and not hopeless.converged
    assert hopeless.cost == pytest.approx(costs[expected - 1], rel=SAME_PATH)
    above = refit.output_error_fit(
        (), start, data, groups, weights, max_iter=20, reference=1e6 * one.cost
    )
    assert above.iterations == free.iterations
    assert above.cost == pytest.approx(free.cost, rel=SAME_PATH)
