"""Every path, encoding and record layout a user may hand the console command.

A bad path is refused before any work with one line and exit status 2, and nothing is written;
records as measurement software writes them are read; parameter files get complete messages.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys

import numpy as np
import pytest

from cabledamp.cli import build_parser, main
from cabledamp.commands.common import INPUT_FILE, OUTPUT_DIR, OUTPUT_FILE
from cabledamp.core.errors import InputError
from cabledamp.core.params import PARAMETER_NAMES
from cabledamp.core.records import RECORD_COLUMNS, read_record, write_record
from cabledamp.derivation.parameters import load_params

# required options of each command, with values that are fine
REQUIRED = {
    "identify": ["--data", "{record}"],
    "identify-beam": ["--data", "{decay}", "--E", "7e10", "--J", "1e-8", "--L", "0.95"],
    "diagnose": ["--data", "{record}"],
    "commission": ["--data", "{record}", "--out", "{tmp}/commissioned"],
    "simulate-experiment": ["--experiment", "drive1", "--out", "{tmp}/sim.csv"],
}


def _record(n: int = 400) -> dict[str, np.ndarray]:
    t = np.arange(n) * 1e-3
    rng = np.random.default_rng(1)
    return {"t": t, **{c: rng.normal(size=n) for c in RECORD_COLUMNS if c != "t"}}


@pytest.fixture()
def files(tmp_path):
    write_record(tmp_path / "rec.csv", _record())
    write_record(tmp_path / "decay.csv", {"t": np.arange(400) * 1e-3, "a": np.zeros(400)})
    (tmp_path / "afile").write_text("not a folder\n")
    (tmp_path / "latin1.csv").write_bytes("t,a\n0,\xb0\n".encode("latin-1"))
    return tmp_path


def _path_options() -> list[tuple[str, str, str]]:
    parser = build_parser(all_commands=True)
    sub = parser._subparsers._group_actions[0]
    out = []
    for name, p in sub.choices.items():
        for dest, kind in p.get_default("_paths").items():
            flag = next(a.option_strings[0] for a in p._actions if a.dest == dest)
            out.append((name, flag, kind))
    return out


BAD = {
    INPUT_FILE: ["{tmp}/missing.csv", "{tmp}", "{tmp}/afile/x.csv"],
    OUTPUT_FILE: ["{tmp}/afile/x.out", "{tmp}", "/proc/nope/x.out"],
    OUTPUT_DIR: ["{tmp}/afile/sub", "{tmp}/afile", "/proc/nope"],
}


def test_every_command_declares_its_paths():
    options = _path_options()
    commands = {c for c, _, _ in options}
    assert {"run", "generate", "identify", "diagnose", "export-fmu", "params"} <= commands
    assert ("generate", "--out", OUTPUT_DIR) in options
    assert ("diagnose", "--data", INPUT_FILE) in options
    assert ("export-fmu", "--out", OUTPUT_FILE) in options


@pytest.mark.parametrize(("command", "flag", "kind"), _path_options())
def test_a_bad_path_is_refused_before_any_work(files, capsys, command, flag, kind):
    tmp = str(files)
    base = [
        a.format(record=files / "rec.csv", decay=files / "decay.csv", tmp=tmp)
        for a in REQUIRED.get(command, [])
    ]
    for bad in BAD[kind]:
        bad = bad.format(tmp=tmp)
        before = sorted(os.listdir(files))
        args = [command, *base]
        if flag in args:  # replace the required value
            i = args.index(flag)
            args[i + 1] = bad
        else:
            args += [flag, bad]
        assert main(args) == 2, args
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
        assert err[0].startswith(f"cabledamp {command}: ")
        assert flag in err[0]
        assert sorted(os.listdir(files)) == before  # nothing written


@pytest.mark.parametrize("command", ["identify", "diagnose", "identify-beam"])
def test_a_record_that_is_not_utf8_is_one_line(files, capsys, command):
    args = [
        a.format(record=files / "latin1.csv", decay=files / "latin1.csv", tmp=files)
        for a in REQUIRED[command]
    ]
    assert main([command, *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "UTF-8" in err[0] and "latin1.csv" in err[0]


def test_non_utf8_parameter_file(files, capsys):
    assert main(["modes", "--params", str(files / "latin1.csv")]) == 2
    assert "UTF-8" in capsys.readouterr().err


def test_negative_numbers_are_values_and_the_prefix_is_not_doubled(files, capsys):
    for e in (["--E", "-70e9"], ["--E=-70e9"]):
        args = ["identify-beam", "--data", str(files / "decay.csv"), *e, "--J", "1e-8", "--L", "1"]
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert "expected one argument" not in err
        assert err.count("identify-beam") == 1, err
        assert "'E'" in err


def test_help_is_quick_and_shows_defaults():
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "cabledamp.cli", "--help"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0 and "export-linear" in proc.stdout and "design" in proc.stdout
    heavy = [
        m for m in ("sympy", "casadi", "numpy", "scipy", "matplotlib") if f" {m}\n" in proc.stderr
    ]
    assert heavy == []
    proc = subprocess.run(
        [sys.executable, "-m", "cabledamp.cli", "simulate-experiment", "--help"],
        capture_output=True,
        text=True,
    )
    assert "(default 1000; shaker: the controller" in " ".join(proc.stdout.split())


# ---------------------------------------------------------------------------------------
# records as measurement software writes them
# ---------------------------------------------------------------------------------------
def _csv(cols: dict[str, np.ndarray], names: list[str], sep: str, decimal: str = ".") -> str:
    rows = []
    for k in range(len(cols["t"])):
        cells = [
            repr(float(cols[re.split(r"[ [(]", n)[0]][k])).replace(".", decimal) for n in names
        ]
        rows.append(sep.join(cells))
    return "\n".join([sep.join(names), *rows]) + "\n"


@pytest.mark.parametrize(
    ("bom", "comment", "sep", "decimal", "units"),
    [
        (True, False, ",", ".", False),
        (False, True, ",", ".", False),
        (False, False, ";", ".", False),
        (False, False, ";", ",", True),
        (False, True, "\t", ".", True),
        (False, False, "\t", ",", True),
        (True, True, ",", ".", True),
    ],
)
def test_records_from_measurement_software(tmp_path, bom, comment, sep, decimal, units):
    cols = _record()
    names = ["x_n", "t", "phi2", "i2", "i1", "phi1", "x", "extra"]  # free order, no w
    cols["extra"] = np.ones_like(cols["t"])
    unit = {"t": "s", "i1": "A", "i2": "A", "phi1": "rad", "phi2": "rad", "x": "m", "x_n": "m"}
    header = [f"{n} [{unit[n]}]" if units and n in unit else n for n in names]
    text = _csv(cols, header, sep, decimal)
    if comment:
        text = "# recorded 2026-12-15 on the stand\n# fs = 1 kHz\n" + text
    path = tmp_path / "r.csv"
    path.write_bytes(("\ufeff" if bom else "").encode() + text.encode("utf-8"))
    rec = read_record(path)
    for n in RECORD_COLUMNS[:-1]:
        np.testing.assert_allclose(rec[n], cols[n], rtol=1e-15)
    assert np.all(rec["w"] == 0.0)


def test_units_are_converted_and_unknown_units_refused(tmp_path):
    cols = _record()
    names = ["t (ms)", "i1 [mA]", "i2 [A]", "phi1 [deg]", "phi2 (rad)", "x [mm]", "x_n[m]"]
    scaled = dict(cols, t=cols["t"] * 1e3, i1=cols["i1"] * 1e3, phi1=np.degrees(cols["phi1"]))
    scaled["x"] = cols["x"] * 1e3
    path = tmp_path / "u.csv"
    path.write_text(_csv(scaled, names, ","))
    rec = read_record(path)
    for n in ("t", "i1", "phi1", "x"):
        np.testing.assert_allclose(rec[n], cols[n], rtol=1e-12, atol=1e-15)
    path.write_text(
        _csv(
            cols,
            ["t [s]", "i1 [A]", "i2 [A]", "phi1 [rad]", "phi2 [rad]", "x [furlong]", "x_n"],
            ",",
        )
    )
    with pytest.raises(InputError, match="furlong") as err:
        read_record(path)
    assert err.value.field == "x"


def test_missing_columns_are_listed_and_optional_ones_named(tmp_path):
    cols = _record()
    path = tmp_path / "m.csv"
    path.write_text(_csv(cols, ["t [s]", "i1", "i2", "phi1", "x"], ","))
    with pytest.raises(InputError) as err:
        read_record(path)
    msg = str(err.value)
    assert "missing columns phi2, x_n" in msg
    assert "optional: w" in msg
    assert "the header has t, i1, i2, phi1, x" in msg


def test_written_records_carry_units_and_read_back(tmp_path):
    cols = _record()
    write_record(tmp_path / "w.csv", cols)
    head = (tmp_path / "w.csv").read_text().splitlines()[0]
    assert head.startswith("t [s],i1 [A],i2 [A],phi1 [rad],phi2 [rad],x [m],x_n [m],w [N]")
    rec = read_record(tmp_path / "w.csv")
    np.testing.assert_allclose(rec["x_n"], cols["x_n"], rtol=1e-9)


# ---------------------------------------------------------------------------------------
# parameter files
# ---------------------------------------------------------------------------------------
def test_a_partial_file_lists_every_missing_key(tmp_path, capsys):
    path = tmp_path / "partial.toml"
    path.write_text("m = 1.0\nk = 4000.0\nb = 0.5\nk_L = 3e4\n")
    assert main(["modes", "--params", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    for name in PARAMETER_NAMES[4:]:
        assert name in err[0]
    assert "cabledamp params" in err[0] and "contract" not in err[0]


def test_set_overrides_a_key_on_every_params_command(tmp_path, capsys):
    parser = build_parser(all_commands=True)
    sub = parser._subparsers._group_actions[0]
    with_params = [n for n, p in sub.choices.items() if p.get_default("_paths").get("params")]
    for name in with_params:
        flags = {f for a in sub.choices[name]._actions for f in a.option_strings}
        assert "--set" in flags, name
    js = tmp_path / "p.json"
    assert main(["params", "--set", "k_L=3e4", "--set", "Ts=5e-4", "--json", str(js)]) == 0
    import json

    got = json.loads(js.read_text())["parameters"]
    assert got["k_L"] == 3e4 and got["Ts"] == 5e-4
    assert main(["params", "--set", "k_L"]) == 2
    assert main(["params", "--set", "nope=1"]) == 2
    assert "nope" in capsys.readouterr().err


def test_params_prints_every_key_with_unit(capsys):
    assert main(["params"]) == 0
    out = capsys.readouterr().out
    for name in (*PARAMETER_NAMES, "Ts", "i_max", "F_pre", "F_min"):
        line = next(ln for ln in out.splitlines() if ln.startswith(f"{name} = "))
        assert "# [" in line
    assert "# tau_c1 = " in out  # an effect that is off, documented
    path_text = out
    import tomllib

    table = tomllib.loads(path_text)
    assert set(load_params()) <= set(table)


# ---------------------------------------------------------------------------------------
# generate --check and the Makefile
# ---------------------------------------------------------------------------------------
@pytest.mark.slow
def test_check_compares_with_the_folders_own_parameters(tmp_path, capsys):
    out = tmp_path / "gen_stiff"
    assert main(["generate", "--set", "k_L=3e4", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["generate", "--check", "--out", str(out)]) == 0  # no --params: its own set
    assert "up to date" in capsys.readouterr().out
    with open(out / "plant.c", "a") as fh:
        fh.write("/* edited */\n")
    assert main(["generate", "--check", "--out", str(out)]) == 1
    captured = capsys.readouterr()
    assert captured.out.splitlines()[1:] == ["  plant.c (not the recorded bytes)"]
    own = out / "parameters.toml"
    command = captured.err.strip().splitlines()[-1].split(": ", 1)[1]
    assert command == f"cabledamp generate --params {own} --out {out}"
    assert main(command.split()[1:]) == 0  # the advice reproduces the folder
    assert main(["generate", "--check", "--out", str(out)]) == 0
    assert "k_L = 30000.0" in own.read_text()
    # an explicit other parameter set: told that the folder holds another one
    capsys.readouterr()
    assert main(["generate", "--check", "--out", str(out), "--set", "k_L=16432"]) == 1
    err = capsys.readouterr().err
    assert "generated from another parameter set" in err


def test_make_creates_the_build_folder(tmp_path):
    import shutil

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if shutil.which("make") is None or shutil.which("cc") is None:
        raise AssertionError("make and cc are needed for the generated C")
    build = tmp_path / "new" / "build"
    proc = subprocess.run(
        ["make", "-s", "-C", os.path.join(root, "generated"), f"O={build}", f"{build}/cabledamp.o"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert (build / "cabledamp.o").is_file()


def test_a_fault_of_the_tool_is_one_line_unless_asked(monkeypatch, capsys):
    import cabledamp.commands.modes as modes

    def broken(args):
        raise RuntimeError("a stage failed")

    monkeypatch.setattr(modes, "run", broken)
    monkeypatch.delenv("CABLEDAMP_TRACEBACK", raising=False)
    assert main(["modes"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "internal error (RuntimeError: a stage failed)" in err[0]
    monkeypatch.setenv("CABLEDAMP_TRACEBACK", "1")
    with pytest.raises(RuntimeError):
        main(["modes"])


@pytest.mark.parametrize(
    "args",
    [
        ["simulate-experiment", "--experiment", "drive1", "--amplitude", "inf"],
        ["simulate-experiment", "--experiment", "drive1", "--amplitude", "-1"],
        ["simulate-experiment", "--experiment", "drive1", "--seed", "-5"],
        ["simulate-experiment", "--experiment", "drive1", "--fs", "nan"],
        ["design", "--zeta", "2"],
        ["design", "--poles", "a,b,c"],
        ["generate", "--substeps", "0"],
        ["params", "--set", "cable_slack=2"],
        ["modes", "--set", "Ts=0"],
        ["export-linear", "--format", "mat", "--out", "{tmp}/q.npz"],
    ],
)
def test_odd_values_are_one_line(tmp_path, capsys, args):
    args = [a.format(tmp=tmp_path) for a in args]
    if args[0] == "simulate-experiment":
        args += ["--out", str(tmp_path / "x.csv"), "--duration", "2"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"cabledamp {args[0]}: "), err
    assert list(tmp_path.iterdir()) == []


def test_export_fmu_without_fmpy_says_what_to_install(tmp_path, capsys, monkeypatch):
    """FMPy (a dependency) ships the FMI 2.0 headers: without it and without FMI2_INCLUDE_DIR,
    one line naming the fix, exit 1, nothing written."""
    monkeypatch.setitem(sys.modules, "fmpy", None)
    monkeypatch.delenv("FMI2_INCLUDE_DIR", raising=False)
    out = tmp_path / "plant.fmu"
    assert main(["export-fmu", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install fmpy" in err[0], err
    assert not out.exists()
