"""Identification (Sec. 2.1) on records the simulator writes for stands that are not the paper's."""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys

import numpy as np
import pytest

from cabledamp.cli import main
from cabledamp.core.params import Params
from cabledamp.core.records import Record, write_record
from cabledamp.derivation.beam import cantilever_stiffness
from cabledamp.derivation.parameters import to_toml
from cabledamp.identification.beam import identify_beam
from cabledamp.identification.cable_drive import IDENTIFIED, identify, verify
from cabledamp.numerics.experiments import decay_experiment, sweep_experiment

DURATION = 20.0

# true stands: the paper's values scaled by up to +-25 %, and other geometry
SCALES = {
    "A": {"k_L": 1.25, "b_L": 0.75, "I_1": 1.2, "I_2": 0.8, "b_M1": 0.8, "b_M2": 1.25,
          "k_t1": 0.75, "k_t2": 1.25},
    "B": {"k_L": 0.75, "b_L": 1.25, "I_1": 0.75, "I_2": 1.25, "b_M1": 1.25, "b_M2": 0.75,
          "k_t1": 1.2, "k_t2": 0.8},
    "C": {"k_L": 1.1, "b_L": 1.2, "I_1": 1.25, "I_2": 1.1, "b_M1": 0.9, "b_M2": 1.2,
          "k_t1": 0.9, "k_t2": 0.75},
}  # fmt: skip
GEOMETRY = {
    "paper": {},
    "asymmetric": {"dx_1": 0.7, "dx_2": 1.4, "y_1": 0.12, "y_2": 0.0, "r_1": 0.025},
    "steep": {"dx_1": 0.5, "dx_2": 0.6, "y_n": 1.2, "r": 0.015, "r_2": 0.03},
}


def _stand(params: Params, scales: str, geometry: str) -> Params:
    p = dict(params)
    for key, factor in SCALES[scales].items():
        p[key] = params[key] * factor
    p.update(GEOMETRY[geometry])
    return p


def _records(true: Params, noise: float, seed: int) -> list[Record]:
    return [
        Record(f"drive{d}.csv", sweep_experiment(true, d, DURATION, noise=noise, seed=seed + d))
        for d in (1, 2)
    ]


def _relerr(result_params: dict[str, float], true: Params, key: str) -> float:
    return abs(result_params[key] / true[key] - 1.0)


@pytest.mark.parametrize(
    ("scales", "geometry", "noise", "seed"),
    [("A", "paper", 1.0, 1), ("B", "asymmetric", 2.0, 7), ("C", "steep", 0.5, 3)],
)
@pytest.mark.slow
def test_identifies_cable_and_drives_of_other_stands(params, scales, geometry, noise, seed):
    true = _stand(params, scales, geometry)
    known = {**params, **GEOMETRY[geometry]}  # the file: geometry and beam right, the rest off
    result = identify(_records(true, noise, seed), known)
    got = result.parameters
    for key in ("k_L", "b_L"):
        assert _relerr(got, true, key) < 0.03, (key, got[key], true[key])
    for key in ("I_1", "I_2", "k_t1", "k_t2"):
        assert _relerr(got, true, key) < 0.05, (key, got[key], true[key])
    for key in ("b_M1", "b_M2"):
        assert _relerr(got, true, key) < 0.25, (key, got[key], true[key])
    for key in IDENTIFIED:
        se = result.std_errors[key]
        assert se is not None and 0 < se < 0.1 * abs(got[key])
    assert set(result.condition_numbers) == {"cable", "drive1", "drive2"}
    assert all(np.isfinite(c) and c >= 1 for c in result.condition_numbers.values())
    assert not result.not_identified


def test_printed_eq21_is_detected_rank_deficient(params):
    true = _stand(params, "A", "paper")
    result = identify(_records(true, 1.0, 11), params)
    for drive in ("drive1", "drive2"):
        info = result.printed_eq21[drive]
        assert info["rank_deficient"] and info["rank"] == 2 and info["columns"] == 3
        assert result.problems[drive].rank == 3  # the corrected matrix has full rank
    assert any("Eq. (21)" in note and "-phidd" in note for note in result.notes)


def test_one_record_leaves_the_unexcited_current_constant_unidentified(params):
    true = _stand(params, "B", "paper")
    rec = Record("d1.csv", sweep_experiment(true, 1, DURATION, noise=1.0, seed=5))
    result = identify([rec], params)
    assert "k_t2" in result.not_identified
    assert result.parameters["k_t2"] == params["k_t2"] and result.std_errors["k_t2"] is None
    assert _relerr(result.parameters, true, "k_L") < 0.03
    assert _relerr(result.parameters, true, "k_t1") < 0.05
    # the rotor of drive 2 still moves with its cable: its inertia is determined
    assert _relerr(result.parameters, true, "I_2") < 0.1


@pytest.mark.slow
def test_verification_tells_the_right_model_from_a_wrong_one(params):
    true = _stand(params, "C", "asymmetric")
    records = _records(true, 1.0, 21)
    result = identify(records, {**params, **GEOMETRY["asymmetric"]})
    good = verify({**params, **GEOMETRY["asymmetric"]}, result, records)
    for check in good.values():
        assert max(check.nrmse.values()) < 0.05
    result.parameters["k_L"] *= 1.3  # a wrong cable stiffness
    bad = verify({**params, **GEOMETRY["asymmetric"]}, result, records)
    for key in good:
        assert bad[key].nrmse["x_n"] > 5 * good[key].nrmse["x_n"]
        assert bad[key].nrmse["full_x_n"] > 3 * good[key].nrmse["full_x_n"]


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    """The console command in this process (its entry point, main), output captured."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return subprocess.CompletedProcess(list(args), code, out.getvalue(), err.getvalue())


@pytest.mark.slow
def test_cli_identify_writes_json_and_plots(tmp_path, params):
    true = _stand(params, "A", "asymmetric")
    paths = []
    for rec in _records(true, 1.0, 31):
        path = tmp_path / rec.source
        write_record(path, rec.columns)
        paths += ["--data", str(path)]
    pfile = tmp_path / "p.toml"
    pfile.write_text(to_toml({**params, **GEOMETRY["asymmetric"]}))
    out = tmp_path / "id.json"
    proc = _cli(
        "identify", *paths, "--params", str(pfile), "--json", str(out), "--report",
        str(tmp_path / "rep"), "--save-params", str(tmp_path / "new.toml"),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(out.read_text())
    assert set(res["parameters"]) == set(IDENTIFIED)
    assert set(res["std_errors"]) == set(IDENTIFIED)
    assert set(res["condition_numbers"]) == {"cable", "drive1", "drive2"}
    assert set(res["nrmse"]) == {"drive1", "drive2"}
    assert abs(res["parameters"]["k_L"] / true["k_L"] - 1) < 0.03
    assert "rank" in json.dumps(res["printed_eq21"]) and "Eq. (21)" in proc.stdout
    pngs = sorted(p.name for p in (tmp_path / "rep").glob("*.png"))
    assert pngs == sorted(
        f"drive{d}_{k}.png" for d in (1, 2) for k in ("cable", "drives", "spectra")
    )
    assert "k_L = " in (tmp_path / "new.toml").read_text()


def _constant_record(params: Params, rng: np.random.Generator) -> dict[str, np.ndarray]:
    t = np.arange(0, DURATION, 1e-3)
    n = len(t)
    q = 2 * np.pi / 2**16
    return {
        "t": t,
        "i1": 2.6 + 0.01 * rng.standard_normal(n),
        "i2": -2.0 + 0.01 * rng.standard_normal(n),
        "phi1": np.full(n, round(0.08 / q) * q),
        "phi2": np.full(n, round(-0.05 / q) * q),
        "x": 5e-6 * rng.standard_normal(n),
        "x_n": 1e-4 + 5e-6 * rng.standard_normal(n),
    }


@pytest.mark.slow
def test_cli_refuses_bad_records_with_one_line(tmp_path, params):
    rng = np.random.default_rng(0)
    good = sweep_experiment(params, 1, 12.0, noise=1.0, seed=2)
    cases = {"constant": (_constant_record(params, rng), "excite")}
    nan = {k: v.copy() for k, v in good.items()}
    nan["x_n"][500] = np.nan
    cases["nan"] = (nan, "NaN")
    cases["missing"] = ({k: v for k, v in good.items() if k != "phi2"}, "phi2")
    jump = {k: v.copy() for k, v in good.items()}
    jump["t"][3000:] += 0.0005
    cases["nonuniform"] = (jump, "uniform")
    for name, (cols, needle) in cases.items():
        path = tmp_path / f"{name}.csv"
        write_record(path, cols)
        out = tmp_path / f"{name}.json"
        proc = _cli("identify", "--data", str(path), "--json", str(out))
        assert proc.returncode == 2, (name, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0] and str(path) in lines[0], (name, lines)
        assert not out.exists()
    # and once through the installed console entry point in a fresh interpreter
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "cabledamp.cli",
            "identify",
            "--data",
            str(tmp_path / "constant.csv"),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "excite" in proc.stderr


@pytest.mark.parametrize(
    ("E", "J", "L", "m", "zeta", "noise", "offset", "seed"),
    [
        (70e9, 1.88e-8, 0.95, 0.998, 4.635e-3, 1.0, 4.42e-3, 0),
        (210e9, 5e-9, 1.2, 1.6, 0.012, 3.0, -0.2, 1),
        (70e9, 3e-8, 0.7, 0.6, 0.002, 0.5, 1.5, 2),
    ],
)
def test_identify_beam_on_simulated_decays(params, E, J, L, m, zeta, noise, offset, seed):
    k = cantilever_stiffness(E, J, L)
    b = 2 * zeta * np.sqrt(k * m)
    beam = {**params, "m": m, "k": k, "b": b}
    rec = Record("decay.csv", decay_experiment(beam, 10.0, noise=noise, seed=seed, offset=offset))
    res = identify_beam(rec, E, J, L)
    f = np.sqrt(k / m) / (2 * np.pi)
    assert res.f_hz == pytest.approx(f, rel=1e-3)
    assert res.fit.f_d_hz == pytest.approx(f * np.sqrt(1 - zeta**2), rel=1e-3)
    assert res.zeta == pytest.approx(zeta, rel=0.03)
    assert res.k == pytest.approx(k, rel=1e-12)
    assert res.m == pytest.approx(m, rel=2e-3)
    assert res.b == pytest.approx(b, rel=0.03)
    assert res.fit.offset == pytest.approx(offset, abs=2e-3)


def test_cli_identify_beam_json_and_refusal(tmp_path, params):
    path = tmp_path / "decay.csv"
    write_record(path, decay_experiment(params, 8.0, noise=1.0, seed=3))
    out = tmp_path / "beam.json"
    proc = _cli("identify-beam", "--data", str(path), "--E", "70e9", "--J", "1.88e-8",
                "--L", "0.95", "--json", str(out))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(out.read_text())
    assert {"f_d_hz", "zeta", "f_hz", "k", "m", "b"} <= set(res)
    assert res["m"] == pytest.approx(params["m"], rel=2e-3)
    flat = tmp_path / "flat.csv"
    t = np.arange(0, 5, 1e-3)
    write_record(flat, {"t": t, "a": np.full_like(t, 0.1)})
    proc = _cli("identify-beam", "--data", str(flat), "--E", "70e9", "--J", "1.88e-8",
                "--L", "0.95", "--json", str(tmp_path / "no.json"))  # fmt: skip
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "no.json").exists()
