"""Doubtful requests and results get a warning on stderr; unreachable calibrations exit 1."""

from __future__ import annotations

import json

from cabledamp.cli import main


def _warnings(err: str, command: str) -> list[str]:
    return [ln for ln in err.splitlines() if ln.startswith(f"cabledamp {command}: warning: ")]


def test_currents_beyond_i_max_and_pushing_cables_are_warned(tmp_path, capsys):
    out, js = tmp_path / "a.csv", tmp_path / "a.json"
    args = ["simulate-experiment", "--experiment", "drive1", "--duration", "3", "--noise", "0"]
    assert main([*args, "--amplitude", "50", "--out", str(out), "--json", str(js)]) == 0
    warned = _warnings(capsys.readouterr().err, "simulate-experiment")
    assert any("i_max = 10 A" in w for w in warned), warned
    assert any("cable 1 would push" in w for w in warned), warned
    assert json.loads(js.read_text())["warnings"] == [w.split("warning: ", 1)[1] for w in warned]
    # the default amplitude keeps both cables taut and the currents within i_max
    assert main([*args, "--out", str(out)]) == 0
    assert _warnings(capsys.readouterr().err, "simulate-experiment") == []


def test_a_slack_effect_the_record_cannot_reveal_is_warned(tmp_path, capsys):
    args = ["simulate-experiment", "--experiment", "drive1", "--duration", "3", "--noise", "0"]
    out = tmp_path / "s.csv"
    assert main([*args, "--set", "cable_slack=true", "--out", str(out)]) == 0
    warned = _warnings(capsys.readouterr().err, "simulate-experiment")
    assert len(warned) == 1 and "never slacken" in warned[0]


def test_unreachable_calibration_targets_exit_1_and_write_nothing(tmp_path, capsys):
    out = tmp_path / "cal.toml"
    args = ["calibrate-geometry", "--set", "k_L=3e4", "--out", str(out)]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "x the stated precision" in err and "--allow-residual" in err
    assert "y_1 = -0.0463 m < 0" in err  # implausible fitted geometry
    assert not out.exists()
    assert main([*args, "--allow-residual"]) == 0
    assert out.exists()
    capsys.readouterr()
    assert main(["calibrate-geometry", "--out", str(out)]) == 0  # the paper's targets: reached
    assert _warnings(capsys.readouterr().err, "calibrate-geometry") == []


def test_identify_report_without_verification_is_refused(tmp_path, capsys):
    rec = tmp_path / "r.csv"
    assert (
        main(
            ["simulate-experiment", "--experiment", "drive1", "--duration", "1", "--out", str(rec)]
        )
        == 0
    )
    report = tmp_path / "rep"
    assert main(["identify", "--data", str(rec), "--no-verify", "--report", str(report)]) == 2
    assert "--no-verify" in capsys.readouterr().err
    assert not report.exists()


def test_run_warns_about_its_reports_calibration(tmp_path, capsys):
    from cabledamp.commands.run import _calibration_doubts
    from cabledamp.derivation.parameters import load_params
    from cabledamp.identification.calibration import calibrate

    stiff = {**load_params(), "k_L": 3e4}
    cal = calibrate(stiff, starts=8).as_dict()
    (tmp_path / "calibration.json").write_text(json.dumps(cal))
    doubts = _calibration_doubts(tmp_path, stiff)
    assert any("y_1 = -0.0463 m < 0" in d for d in doubts), doubts
    assert any("x the stated precision" in d for d in doubts), doubts
    paper = calibrate(load_params(), starts=8).as_dict()
    (tmp_path / "calibration.json").write_text(json.dumps(paper))
    assert _calibration_doubts(tmp_path, load_params()) == []
