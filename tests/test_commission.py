"""`cabledamp commission` on a stand of the independent simulator with a hidden current-loop
lag: the effect is named, the folder checks, and the generated C run against the *true* stand
(`independent_loop.run_loop`, its own equations and integrator) damps as the report predicts."""

from __future__ import annotations

import numpy as np
import pytest
from fixtures import strict_json

from cabledamp.cli import main
from cabledamp.core.records import write_record
from cabledamp.core.sensors import Sensors
from cabledamp.derivation.parameters import load_params, to_toml
from cabledamp.reports.commission_pil import missing_tools
from stands import independent_loop as il
from stands.independent_stand import Stand, make_record

SEED = 1  # a sweep of drive 1 then drive 2, 0.5-30 Hz, a first-order current-loop lag
AMPLITUDE = 2.0  # N


@pytest.fixture(scope="module")
def commissioned(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("commission")
    rec = make_record(("actuator_lag",), np.random.default_rng(SEED), duration=12.0)
    assert rec.effects["actuator_lag"]["order"] == 1
    write_record(tmp / "sweeps.csv", rec.columns)
    (tmp / "stand.toml").write_text(to_toml(rec.start), encoding="utf-8")
    out = tmp / "out"
    args = ["commission", "--params", str(tmp / "stand.toml"), "--data", str(tmp / "sweeps.csv")]
    assert main([*args, "--out", str(out), "--json", str(tmp / "c.json")]) == 0
    result = strict_json((tmp / "c.json").read_text(encoding="utf-8"))  # standard JSON
    return rec, out, result, tmp


@pytest.mark.slow
def test_the_lag_is_named_and_the_keys_identified(commissioned):
    rec, out, result, _ = commissioned
    assert result["missing_effects"] == ["actuator_lag"]
    params = result["parameters"]
    for key in ("k_L", "b_L"):
        assert abs(params[key] / rec.truth[key] - 1) < 0.05, key
    lag = rec.effects["actuator_lag"]
    assert abs(params["T_a1"] / lag["T1"] - 1) < 0.2
    assert abs(params["T_a2"] / lag["T2"] - 1) < 0.2
    assert result["verdict"] in ("meets", "does not meet")
    worst = result["box_worst_nonlinear"]
    assert worst["stable"] is True and worst["resonance_db"] < -20.0
    assert (out / "report.md").read_text(encoding="utf-8").count("![") == 2
    assert (out / "damping.png").stat().st_size > 1000
    assert load_params(out / "parameters.toml")["T_a1"] == params["T_a1"]


@pytest.mark.slow
def test_the_folder_checks_against_the_corrected_model(commissioned):
    _, out, _, _ = commissioned
    args = ["generate", "--check", "--params", str(out / "parameters.toml")]
    assert main([*args, "--out", str(out / "generated")]) == 0


@pytest.mark.slow
def test_the_firmware_on_the_true_stand_does_what_the_report_predicts(commissioned):
    rec, out, result, _ = commissioned
    pred = result["predicted"]
    assert pred["amplitude_n"] == AMPLITUDE
    f_res = pred["f_resonance_hz"]
    grid = pred["f_hz"]
    assert 5.0 in grid and 15.0 in grid and f_res in grid
    stand = Stand(dict(rec.truth), rec.effects)
    stand.reference()
    ctrl = il.CController(out / "generated")
    steps = Sensors.of(load_params(out / "parameters.toml")).steps
    for f in (5.0, f_res, 15.0):
        predicted = pred["reduction_db"][grid.index(f)]
        measured = il.sine_reduction(stand, ctrl, f, AMPLITUDE, steps)
        assert abs(measured - predicted) < 2.0, (f, measured, predicted)
        assert measured > 10.0, (f, measured)


def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,i1,i2,phi1,phi2,x\n0,0,0,0,0,0\n0.001,0,0,0,0,0\n", encoding="utf-8")
    out = tmp_path / "out"
    args = ["commission", "--data", str(bad), "--out", str(out), "--json", str(tmp_path / "j")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cabledamp commission: ")
    assert "x_n" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv"]
    assert main([*args[:-2], "--amplitude", "-1"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.slow
def test_the_fmus_in_the_loop_agree_with_the_prediction(commissioned):
    _, out, result, _ = commissioned
    sil, pred = result["sil"], result["predicted"]
    assert sil["ran"] is True
    assert sil["f_hz"] == [5.0, pred["f_resonance_hz"], 15.0]
    for f, got in zip(sil["f_hz"], sil["reduction_db"], strict=True):
        assert abs(got - pred["reduction_db"][pred["f_hz"].index(f)]) < 2.0, (f, got)
    assert sil["largest_difference_db"] < 2.0
    assert all((out / "fmu" / name).is_file() for name in ("plant.fmu", "controller.fmu"))


@pytest.mark.slow
def test_the_harness_on_the_target_matches_x86_or_says_why_not(commissioned):
    _, _, result, _ = commissioned
    pil = result["pil"]
    if missing_tools():
        assert pil["ran"] is False and "not installed" in pil["reason"]
        return
    assert pil["ran"] is True and pil["passed"] is True
    assert pil["target"] == "cortex-m7"  # a double folder
    assert max(pil["max_abs_difference"][k] for k in ("i1", "i2")) < 1e-6


@pytest.mark.slow
def test_a_single_precision_folder_without_sil_and_pil(commissioned):
    _, _, first, tmp = commissioned
    out = tmp / "single"
    args = ["commission", "--params", str(tmp / "stand.toml"), "--data", str(tmp / "sweeps.csv")]
    args += ["--precision", "single", "--no-sil", "--no-pil", "--out", str(out)]
    assert main([*args, "--json", str(tmp / "s.json")]) == 0
    result = strict_json((tmp / "s.json").read_text(encoding="utf-8"))
    assert result["generated"]["precision"] == "single"
    assert result["sil"] == {"ran": False, "reason": "not run (--no-sil)"}
    assert result["pil"]["ran"] is False
    assert "float" in (out / "generated" / "README.md").read_text(encoding="utf-8")
    check = ["generate", "--check", "--params", str(out / "parameters.toml")]
    assert main([*check, "--out", str(out / "generated")]) == 0
    # the prediction is the design's loop: the folder's precision does not enter it
    assert result["predicted"]["reduction_db"] == first["predicted"]["reduction_db"]
