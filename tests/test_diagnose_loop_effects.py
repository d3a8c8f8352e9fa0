"""``diagnose --controller``: the named effect, the gap shrinking, no false alarm (slow).

Records of 12 s (the sweep 0.5-20 Hz over 11 s) of the Sec. 4 test with the bundled
controller: from cabledamp's own loop with one effect hidden, and from the independent closed-
loop stand (`stands.independent_loop`, the generated C in the loop, quantized
encoders) whose parameters differ from those the controller was designed for.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cabledamp.cli import main
from cabledamp.control.embedded import design_embedded_controller
from cabledamp.control.shaker import ShakerTest, shaker_experiment
from cabledamp.core.records import write_record
from cabledamp.derivation.parameters import load_params
from cabledamp.diagnosis.loop_workflow import UNEXPLAINED_SCORE, diagnose_closed_loop

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
SHORT = ShakerTest(duration=12.0)
HIDDEN = {
    "actuator_lag": {"T_a1": 1.9e-3, "T_a2": 1.9e-3},
    "measurement_delay": {"tau_d": 2.1e-3},
}


@pytest.fixture(scope="module")
def design():
    p = dict(load_params(ROOT / "generated" / "parameters.toml"))
    return p, design_embedded_controller(p)


@pytest.mark.parametrize("effect", sorted(HIDDEN))
def test_hidden_effect_is_named_and_the_gap_shrinks(design, effect):
    p, ctrl = design
    cols = shaker_experiment({**p, **HIDDEN[effect]}, ctrl, SHORT, seed=11)
    diag = diagnose_closed_loop(cols, p, ctrl, effect)
    assert diag.missing_effects == [effect], [r.ranking for r in diag.rounds]
    assert diag.gap_after < diag.gap_before
    assert diag.final.score < 0.5 * diag.baseline.score and diag.final.score < 2.0
    for key, true in HIDDEN[effect].items():
        assert diag.parameters[key] == pytest.approx(true, rel=0.25), key


def test_no_effect_no_alarm(design):
    p, ctrl = design
    cols = shaker_experiment(p, ctrl, SHORT, seed=12)
    diag = diagnose_closed_loop(cols, p, ctrl, "none")
    assert diag.missing_effects == []
    assert diag.final.score < UNEXPLAINED_SCORE


def test_a_stand_unlike_the_design_model_no_alarm(design):
    """The independent stand, its parameters drawn about the ones the controller was designed
    for: the refit nominal parameters take the difference up, nothing is named."""
    from stands import independent_loop as il

    p, ctrl = design
    if il.find_compiler() is None:
        pytest.skip("no C compiler (cc, gcc or clang; or $CC) to build generated/ with")
    c_ctrl = il.CController(ROOT / "generated")
    rec = il.make_loop_record((), np.random.default_rng(31), c_ctrl, duration=12.0)
    diag = diagnose_closed_loop(rec.columns, p, ctrl, "independent")
    assert diag.missing_effects == [], rec.description
    moved = [k for k in ("k_L", "b_M1", "I_2") if abs(rec.truth[k] / p[k] - 1) > 0.03]
    assert moved, "the drawn stand differs from the design model"


def test_unequal_second_order_current_loops_are_named_a_lag(design):
    """The independent stand's current loops of second order (zeta 0.7), unequal drives: the
    lag changes how the sensor noise feeds through the loop, and is named (`actuator_lag`,
    the first-order form with the same low-frequency delay)."""
    from stands import independent_loop as il

    p, ctrl = design
    if il.find_compiler() is None:
        pytest.skip("no C compiler (cc, gcc or clang; or $CC) to build generated/ with")
    lag = {"T1": 1.4e-3, "T2": 2.6e-3, "order": 2}
    rng = np.random.default_rng(41)
    c_ctrl = il.CController(ROOT / "generated")
    rec = il.make_loop_record(("actuator_lag",), rng, c_ctrl, 12.0, forms={"actuator_lag": lag})
    diag = diagnose_closed_loop(rec.columns, p, ctrl, "independent, lag")
    assert diag.missing_effects == ["actuator_lag"], rec.description
    assert diag.final.score < 0.5 * diag.baseline.score
    assert diag.parameters["T_a2"] > diag.parameters["T_a1"]


def test_command_writes_json_parameters_and_report(tmp_path, design, capsys):
    p, ctrl = design
    cols = shaker_experiment({**p, **HIDDEN["actuator_lag"]}, ctrl, SHORT, seed=13)
    data = tmp_path / "shaker.csv"
    write_record(data, cols)
    out = tmp_path / "result.json"
    args = ["diagnose", "--data", str(data), "--controller", str(ROOT / "generated")]
    args += ["--json", str(out), "--out-params", str(tmp_path / "corrected.toml")]
    assert main([*args, "--report", str(tmp_path / "report")]) == 0
    printed = capsys.readouterr().out
    result = json.loads(out.read_text())
    assert result["missing_effect"] == "actuator_lag" == result["missing_effects"][0]
    assert result["gap_after"] < result["gap_before"]
    damping = result["closed_loop"]["damping"]
    assert {"record", "model before", "re-designed controller, after"} <= set(damping)
    assert "T_a1" in (tmp_path / "corrected.toml").read_text()
    assert (tmp_path / "report" / "diagnose_loop_frf.png").read_bytes()[:4] == b"\x89PNG"
    assert "missing effects: actuator_lag" in printed
