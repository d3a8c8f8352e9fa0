"""Every ``--json FILE`` is standard JSON (RFC 8259): a non-finite number is written as null,
never as the NaN / Infinity tokens Python's json module writes by default."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fixtures import strict_json as _strict

from cabledamp.cli import COMMANDS as ALL_COMMANDS
from cabledamp.cli import build_parser, main
from cabledamp.core.fileio import json_text, to_plain, write_json

ROOT = Path(__file__).resolve().parents[1]


def test_the_strict_parser_refuses_what_python_writes_by_default() -> None:
    with pytest.raises(ValueError, match="NaN"):
        _strict(json.dumps({"a": float("nan")}))
    with pytest.raises(ValueError, match="Infinity"):
        _strict(json.dumps([float("-inf")]))


@dataclasses.dataclass
class _Row:
    name: str
    value: float
    values: np.ndarray


def test_the_writer_turns_every_non_finite_number_into_null(tmp_path: Path) -> None:
    """Python's and numpy's NaN and infinities, in arrays, nested containers and dataclasses,
    are null; finite numbers, integers, booleans and strings are kept as they were."""
    result = {
        "nan": float("nan"),
        "inf": float("inf"),
        "minus_inf": -float("inf"),
        "f32_nan": np.float32("nan"),
        "f64_inf": np.float64("inf"),
        "array": np.array([1.5, np.nan, -np.inf]),
        "matrix": np.array([[np.nan, 2.0], [3.0, np.inf]], dtype=np.float32),
        "nested": {"deep": [(np.nan, 1), {"x": np.inf}]},
        "row": _Row("r", float("nan"), np.array([np.nan, 4.0])),
        "finite": np.float32(0.5),
        "int": np.int64(7),
        "flag": np.bool_(True),
        "text": "nan",
    }
    path = tmp_path / "out.json"
    write_json(path, result)
    got = _strict(path.read_text())
    assert got == {
        "nan": None,
        "inf": None,
        "minus_inf": None,
        "f32_nan": None,
        "f64_inf": None,
        "array": [1.5, None, None],
        "matrix": [[None, 2.0], [3.0, None]],
        "nested": {"deep": [[None, 1], {"x": None}]},
        "row": {"name": "r", "value": None, "values": [None, 4.0]},
        "finite": 0.5,
        "int": 7,
        "flag": True,
        "text": "nan",
    }
    assert type(got["int"]) is int and type(got["flag"]) is bool
    with np.errstate(over="ignore"):
        assert to_plain(np.float64(1e300) * 1e10) is None  # an overflow to inf
    assert _strict(json_text([np.nan])) == [None]


def _no_nulls(obj: Any, where: str = "") -> list[str]:
    """Where ``obj`` holds null (a command's result on the bundled defaults has none)."""
    if obj is None:
        return [where]
    if isinstance(obj, dict):
        return [w for k, v in obj.items() for w in _no_nulls(v, f"{where}.{k}")]
    if isinstance(obj, list):
        return [w for i, v in enumerate(obj) for w in _no_nulls(v, f"{where}[{i}]")]
    return []


# the cheap commands (a few seconds together), their options besides --json
COMMANDS = {
    "params": ["params"],
    "modes": ["modes"],
    "check-appendix": ["check-appendix"],
    "reproduce": ["reproduce"],
    "export-linear": ["export-linear", "--out", "{tmp}/linear.json"],
    "design": ["design"],
    "calibrate-geometry": ["calibrate-geometry"],
}


@pytest.mark.parametrize("name", list(COMMANDS))
@pytest.mark.slow
def test_a_command_writes_standard_json(name: str, tmp_path: Path, capsys) -> None:
    """The command's --json file parses as strict JSON and holds its result."""
    out = tmp_path / f"{name}.json"
    argv = [a.format(tmp=tmp_path) for a in COMMANDS[name]]
    assert main([*argv, "--json", str(out)]) == 0
    got = _strict(out.read_text(encoding="utf-8"))
    assert isinstance(got, dict) and got
    if name in ("params", "modes", "reproduce"):
        assert _no_nulls(got) == []  # every number of these results is finite


def test_a_record_and_its_identification_write_standard_json(tmp_path: Path, capsys) -> None:
    """simulate-experiment (a 2 s decay) and identify-beam on its record."""
    record = tmp_path / "decay.csv"
    sim = ["simulate-experiment", "--experiment", "decay", "--duration", "2"]
    assert main([*sim, "--out", str(record), "--json", str(tmp_path / "sim.json")]) == 0
    _strict((tmp_path / "sim.json").read_text())
    beam = ["identify-beam", "--data", str(record), "--E", "7e10", "--J", "1e-8", "--L", "0.95"]
    assert main([*beam, "--json", str(tmp_path / "beam.json")]) == 0
    assert _strict((tmp_path / "beam.json").read_text())["f_hz"] > 0


def test_a_non_finite_result_is_written_as_null(tmp_path: Path, monkeypatch, capsys) -> None:
    """A command whose result holds NaN and infinities (modes, with its table made so): the
    file is strict JSON with null in their places."""
    import cabledamp.commands.modes as modes

    real = modes.modal_table

    def with_nan(params: dict) -> dict:
        table = real(params)
        table["torque_mode"][0]["zeta"] = float("nan")
        table["real_poles"]["beam"] = np.array([np.inf, -np.inf], dtype=np.float32)
        return table

    monkeypatch.setattr(modes, "modal_table", with_nan)
    out = tmp_path / "modes.json"
    assert main(["modes", "--json", str(out)]) == 0
    got = _strict(out.read_text())
    assert got["torque_mode"][0]["zeta"] is None
    assert got["real_poles"]["beam"] == [None, None]
    assert got["torque_mode"][0]["f_hz"] > 0


# the commands that take minutes (run: tests/test_run.py parses its JSON as strictly)
SLOW_COMMANDS = ("identify", "diagnose", "generate", "export-fmu", "robustness")
ELSEWHERE = {"run", "simulate-experiment", "identify-beam", "commission"}


def _json_commands() -> set[str]:
    """The commands whose parser has a --json option."""
    parser = build_parser(all_commands=True)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {
        name
        for name, _, _ in ALL_COMMANDS
        if any("--json" in a.option_strings for a in sub.choices[name]._actions)
    }


def test_every_command_with_json_is_checked_here() -> None:
    assert _json_commands() == set(COMMANDS) | set(SLOW_COMMANDS) | ELSEWHERE


@pytest.mark.slow
def test_the_computing_commands_write_standard_json(tmp_path: Path, capsys) -> None:
    """identify, diagnose (open and closed loop), generate, export-fmu and robustness on short
    records and small inputs: each --json file parses as strict JSON."""

    def strict_run(name: str, *argv: str, code: int = 0) -> dict:
        out = tmp_path / f"{name}.json"
        assert main([*argv, "--json", str(out)]) == code, capsys.readouterr().err
        got = _strict(out.read_text(encoding="utf-8"))
        assert isinstance(got, dict) and got
        return got

    sim = ["simulate-experiment", "--duration", "12", "--seed", "4"]
    for drive in ("drive1", "drive2"):
        assert main([*sim, "--experiment", drive, "--out", str(tmp_path / f"{drive}.csv")]) == 0
    records = [str(tmp_path / "drive1.csv"), str(tmp_path / "drive2.csv")]
    got = strict_run("identify", "identify", "--data", records[0], "--data", records[1])
    assert got["parameters"]["k_L"] > 0
    got = strict_run("diagnose", "diagnose", "--data", records[0])
    assert got["workflow"] == "open_loop" and got["rounds"]
    shaker = tmp_path / "shaker.csv"
    loop = ["--controller", str(ROOT / "generated")]
    args = ["simulate-experiment", "--experiment", "shaker", "--duration", "12", *loop]
    assert main([*args, "--out", str(shaker)]) == 0
    got = strict_run("loop", "diagnose", "--data", str(shaker), *loop)
    assert got["workflow"] == "closed_loop" and got["closed_loop"]["damping"]
    assert {c["status"] for r in got["rounds"] for c in r["candidates"]} <= {
        "ok",
        "absent",
        "failed",
        "not_tried",
    }
    got = strict_run("generate", "generate", "--out", str(tmp_path / "gen"))
    assert got["files"]
    fmu = tmp_path / "plant.fmu"
    assert strict_run("fmu", "export-fmu", "--out", str(fmu))["guid"]
    box = tmp_path / "box.toml"
    box.write_text(
        "extra_delay = [0, 0]\nT_a = [0.0, 0.0]\ntau_c = [0.0, 0.0]\n"
        "k_L = [0.0, 0.0]\nI = [0.0, 0.0]\nk_t = [0.0, 0.0]\n"
    )
    assert strict_run("robustness", "robustness", "--box", str(box))["total"] == 1
