"""The independent closed-loop simulator of the shaker test (Sec. 4) with the generated C
controller in the loop: agreement with cabledamp's own closed loop, records with each listed
effect, quantization inside the loop."""

from __future__ import annotations

import numpy as np
import pytest

from cabledamp.core.records import RECORD_COLUMNS
from stands import independent_loop as il
from stands.independent_stand import LISTED


@pytest.fixture(scope="module")
def ctrl() -> il.CController:
    if il.find_compiler() is None:
        pytest.skip("no C compiler (cc, gcc or clang; or $CC) to build generated/ with")
    return il.CController(il.GENERATED)


def test_controller_numbers(ctrl: il.CController) -> None:
    assert ctrl.Ts == pytest.approx(1e-3)
    assert ctrl.io_delay == 1
    (lo1, hi1), (lo2, hi2) = ctrl.limits
    assert lo1 < ctrl.u_pre[0] < hi1 and lo2 < ctrl.u_pre[1] < hi2
    ctrl.reset()
    u, flag = ctrl.step(np.array([0.0, 0.0, 0.0, 0.0]))
    assert flag == 0 and u == pytest.approx(ctrl.u_pre)  # the first sample takes references


def test_agrees_with_cabledamp_closed_loop(ctrl: il.CController) -> None:
    diff = il.sanity_check_loop(duration=5.0)
    for name in ("x_n", "i1", "i2", "phi1", "phi2"):
        assert diff[name] < 1e-3, (name, diff)
    assert diff["w"] < 1e-12


@pytest.mark.parametrize("labels", [(), *((name,) for name in LISTED)])
def test_record_with_each_listed_effect(ctrl: il.CController, labels: tuple[str, ...]) -> None:
    rec = il.make_loop_record(labels, np.random.default_rng(7), ctrl, duration=4.0)
    assert list(rec.columns) == list(RECORD_COLUMNS)
    n = int(round(4.0 / ctrl.Ts)) + 1
    for name, col in rec.columns.items():
        assert col.shape == (n,) and np.all(np.isfinite(col)), name
    assert np.diff(rec.columns["t"]) == pytest.approx(ctrl.Ts)
    (lo1, hi1), (lo2, hi2) = ctrl.limits
    i1, i2 = rec.applied[:, 0], rec.applied[:, 1]
    assert lo1 <= i1.min() and i1.max() <= hi1 and lo2 <= i2.min() and i2.max() <= hi2
    assert not np.any(rec.fault_flags), rec.description
    assert rec.applied[0] == pytest.approx(ctrl.u_pre)  # preload until the first command
    lead = rec.columns["w"][: int(0.9 / ctrl.Ts)]
    assert np.std(lead) < 0.03  # at rest but for the force sensor's noise
    assert 0.9 < np.max(np.abs(rec.columns["w"])) < 2.1
    for name in labels:
        assert name in rec.effects
    if "cable_slack" in labels:  # the controller keeps the cables taut
        assert rec.effects["cable_slack"] == {"form": "never slackens"}
        assert rec.labels == ()
    else:
        assert rec.labels == labels


def test_encoders_quantized_inside_the_loop(ctrl: il.CController) -> None:
    rec = il.make_loop_record((), np.random.default_rng(3), ctrl, duration=4.0)
    bits = int(rec.description.split("-bit")[0].rsplit(" ", 1)[1])
    q = 2 * np.pi / 2**bits
    for name in ("phi1", "phi2"):
        steps = rec.columns[name] / q
        assert np.max(np.abs(steps - np.round(steps))) < 1e-6
        assert np.count_nonzero(np.diff(rec.columns[name])) < 0.9 * len(steps)  # held counts


def test_stand_spreads(ctrl: il.CController) -> None:
    from cabledamp.derivation.parameters import load_params
    from stands.independent_stand import BEAM, GEOMETRY, PERTURBED

    nominal = dict(load_params())
    rng = np.random.default_rng(5)
    for _ in range(50):
        p = il._draw_loop_stand(nominal, rng)
        for keys, spread in ((PERTURBED, 0.1), (BEAM, 0.05), (GEOMETRY, 0.0)):
            for k in keys:
                assert abs(p[k] / nominal[k] - 1.0) <= spread + 1e-12, k
    rec = il.make_loop_record((), rng, ctrl, 4.0, nominal=nominal, noise=0.0, perturb=False)
    assert rec.truth == nominal
    assert np.std(rec.columns["x_n"][1200:]) > 1e-6  # the shaker moves the tip


@pytest.mark.slow
@pytest.mark.parametrize("labels", [(), ("measurement_delay",), ("actuator_lag",)])
def test_full_length_record(ctrl: il.CController, labels: tuple[str, ...]) -> None:
    rec = il.make_loop_record(labels, np.random.default_rng(11), ctrl)
    assert len(rec.columns["t"]) == 24001
    assert not np.any(rec.fault_flags), rec.description
    assert rec.seconds < 60.0
