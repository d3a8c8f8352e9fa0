"""The discrepancy workflow (`cabledamp diagnose`): hidden effects, the command, bad input."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from cabledamp.cli import main
from cabledamp.core.records import write_record
from cabledamp.derivation.effects import EFFECT_KEYS, EFFECT_NAMES, active_effects, build_model
from cabledamp.derivation.parameters import load_params, to_toml, validate
from cabledamp.diagnosis import record
from cabledamp.diagnosis.workflow import diagnose
from cabledamp.numerics.experiments import preload_currents, sweep_experiment
from stands import independent_stand as stand

# records of the independent stand simulator (`stands.independent_stand`:
# hand-written right-hand side, scipy solve_ivp, other effect forms, excitations and noise);
# seed 100 and up were never used for calibration.  The full confusion runs are in
# benchmarks/bench_independent.py.
INDEPENDENT_SEED = 100
SLICE: tuple[tuple[tuple[str, ...], list[str]], ...] = (
    ((), []),
    (("coulomb_friction", "measurement_delay"), ["measurement_delay", "coulomb_friction"]),
    (("cogging_torque",), ["unexplained"]),
)
DATA = Path(__file__).resolve().parent / "data"


SLACK_SEED = 12
LAG_FRICTION_SEED = 3  # a record of the pair with a second-order lag and tanh friction


@pytest.mark.slow
def test_dry_friction_is_confirmed_by_the_drive_equations() -> None:
    """The equation-error estimate of dry friction beside the output-error refit: within 20 %
    of the stand's torque where a drive has friction, on the torque scale of the k_ti given
    (also beside a current lag the model does not hold; sticking samples left out), near zero
    where a slack cable leaves a drive free to integrate its current sensor's drift (a
    friction the output error alone may fit)."""
    from cabledamp.diagnosis.equation_error import dry_friction_estimate

    rng = np.random.default_rng(11)
    rec = stand.make_record(("coulomb_friction",), rng, duration=10.0)
    data = record.prepare(rec.columns)
    se: dict[str, float] = {}
    kt = {k: rec.truth[k] for k in ("k_t1", "k_t2")}
    seen = dry_friction_estimate(data, {**rec.start, **kt}, ("coulomb_friction",), se)
    true = rec.effects["coulomb_friction"]
    for j in (1, 2):
        assert abs(seen[f"tau_c{j}"] - true[f"tau{j}"]) < 0.2 * max(true["tau1"], true["tau2"])
        if true[f"tau{j}"] > 0:  # distinguishable from zero where the drive has friction
            assert seen[f"tau_c{j}"] > 2.0 * se[f"tau_c{j}"] > 0.0
    # the drive equations fix no scale of their own: the torque is an equivalent current
    # times the k_ti given
    doubled = {k: 2.0 * v for k, v in kt.items()}
    twice = dry_friction_estimate(data, {**rec.start, **doubled}, ("coulomb_friction",))
    assert twice == pytest.approx({k: 2.0 * v for k, v in seen.items()}, rel=1e-9, abs=1e-12)
    # a current lag (second order) the model does not hold yet does not hide tanh friction
    rec = stand.make_record(
        ("actuator_lag", "coulomb_friction"),
        np.random.default_rng(LAG_FRICTION_SEED),
        duration=10.0,
    )
    assert rec.effects["coulomb_friction"]["form"] == "tanh"
    kt = {k: rec.truth[k] for k in ("k_t1", "k_t2")}
    data = record.prepare(rec.columns)
    seen = dry_friction_estimate(data, {**rec.start, **kt}, ("coulomb_friction",))
    true = rec.effects["coulomb_friction"]
    for j in (1, 2):
        assert abs(seen[f"tau_c{j}"] - true[f"tau{j}"]) < 0.2 * max(true["tau1"], true["tau2"])
    rec = stand.make_record(("cable_slack",), np.random.default_rng(SLACK_SEED), duration=10.0)
    assert rec.labels == ("cable_slack",)  # its cables do slacken
    data = record.prepare(rec.columns)
    seen = dry_friction_estimate(data, rec.start, ("cable_slack", "coulomb_friction"))
    assert max(abs(v) for v in seen.values()) < 0.003  # the stand's torques are 0.012-0.035


@pytest.mark.slow
def test_a_second_mode_in_series_is_named() -> None:
    """A second mode of the independent stand in series (modal superposition, the beam's m
    and k as a decay test and Eq. (11) would give them) is found in the coupled-mass form:
    named, with the tip mass refit below the one-mode value, the gap down by a third."""
    rec = stand.make_record(("second_beam_mode",), np.random.default_rng(3), duration=16.0)
    assert rec.effects["second_beam_mode"]["form"] == "series"
    diag = diagnose(rec.columns, rec.start, source="independent")
    assert diag.named == ["second_beam_mode"], (diag.missing_effects, rec.description)
    assert diag.parameters["m"] < 0.8 * rec.start["m"]
    assert diag.parameters["k"] == rec.start["k"]
    assert diag.gap_after < 0.7 * diag.gap_before


WEAK_MODE_SEED = 117  # a coupled second mode at 37 Hz that x_n alone shows too faintly


@pytest.mark.slow
def test_a_mode_seen_mostly_in_the_drive_encoders_is_named() -> None:
    """A coupled second mode of the independent stand whose x_n gap improvement stays under
    the family's threshold is named on the drive encoders' held-out gaps (x_n's not worse)."""
    from cabledamp.diagnosis.selection import encoders_open

    rng = np.random.default_rng(WEAK_MODE_SEED)
    rec = stand.make_record(("second_beam_mode",), rng, duration=10.0)
    assert rec.effects["second_beam_mode"]["form"] == "coupled"
    diag = diagnose(rec.columns, rec.start, source="independent")
    assert diag.named == ["second_beam_mode"], (diag.missing_effects, rec.description)
    mode = next(c for c in diag.steps[0].ranking if c.name == "second_beam_mode")
    assert mode.passes_encoders and not mode.passes_x_n
    assert encoders_open(diag.data, diag.baseline)  # x_n leaves little above its floor
    before, after = diag.channel_gaps["none"], diag.channel_gaps["final"]
    assert after["phi1"] + after["phi2"] < 0.8 * (before["phi1"] + before["phi2"])
    assert after["x_n"] <= before["x_n"]


@pytest.mark.slow
def test_independent_records_slice(capsys: pytest.CaptureFixture[str]) -> None:
    """On records cabledamp did not make: nothing named on an effect-free stand, both effects
    of a pair in the order of their size, an effect outside the list answered "unexplained"
    (never a listed name); the fitted delay within 15 %; the gap ends near the noise floor
    when the named effects explain the record."""
    from cabledamp.diagnosis.selection import encoders_open

    rows = []
    for labels, expected in SLICE:
        rng = np.random.default_rng(INDEPENDENT_SEED)
        rec = stand.make_record(labels, rng, duration=10.0)
        t0 = time.perf_counter()
        diag = diagnose(rec.columns, rec.start, source="independent")
        rows.append((labels, diag.missing_effects, time.perf_counter() - t0))
        assert diag.missing_effects == expected, (labels, diag.missing_effects, rec.description)
        out = diag.as_json()
        assert out["missing_effect"] == (expected[0] if expected else "none")
        gaps = [g["gap"] for g in out["gaps"]]
        assert gaps[0] == diag.gap_before and gaps[-1] == diag.gap_after
        if expected and expected[-1] == "unexplained":
            assert diag.unexplained_gap > 2.0 * out["noise_floor"]["gap_floor"]
            assert out["unexplained_rest"]["equation"] in ("drive1", "drive2")
            # beyond the list: a term periodic in a drive angle, confirmed on held-out data,
            # written into the parameter file, and the model value carries it
            term = out["discovered_terms"][0]
            assert term["in_parameter_file"] and "drive" in term["equation"]
            assert "sin(" in term["expression"] and term["gap_after"] < diag.unexplained_gap / 3
            assert term["gap_after"] == pytest.approx(diag.gap_after)
            keys = [k for k in diag.parameters if k.startswith("term_drive")]
            assert set(keys) == set(term["coefficients"])
            text = to_toml(diag.parameters)
            model = build_model(validate(tomllib.loads(text), "extended"))
            assert all(k in model.effects for k in keys)
        else:
            assert diag.gap_after < 2.0 * out["noise_floor"]["gap_floor"]
        if "measurement_delay" in expected:
            # a gap many times the floor: the effect must show in x_n, not only the encoders
            assert not encoders_open(diag.data, diag.baseline)
            tau = rec.effects["measurement_delay"]["tau"]
            assert diag.parameters["tau_d"] == pytest.approx(tau, rel=0.15)
            assert all(g1 < g0 for g0, g1 in zip(gaps[:-1], gaps[1:-1], strict=False))
    with capsys.disabled():
        print("\nindependent records (hidden -> missing_effects, seconds)")
        for labels, named, sec in rows:
            print(f"  {' + '.join(labels) or 'none':<40} -> {named} ({sec:.0f} s)")


def _cogging_record() -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """A cogging record of the independent stand (a 16 s sweep of drive 2 whose gap is 60
    times the noise floor; the forward selection names a listed effect on it), and the
    parameter file the diagnosis starts from."""
    with np.load(DATA / "cogging_record.npz") as npz:
        columns = {k: npz[k] for k in npz.files}
    return columns, json.loads((DATA / "cogging_record_start.json").read_text())


@pytest.mark.slow
def test_a_listed_effect_that_stood_in_for_a_discovered_term_is_withdrawn() -> None:
    """A cogging torque far above the floor: the forward selection names a listed effect that
    takes a small part of it; with the terms found beyond the list in the model, that effect
    no longer passes its test and is withdrawn -- the answer is "unexplained", the parameter
    file holds the terms and not the effect."""
    columns, start = _cogging_record()
    diag = diagnose(columns, start, source="independent")
    added = [st.added for st in diag.steps if st.added is not None]
    assert added, "the forward selection named nothing: the record no longer tests this"
    assert diag.missing_effects == ["unexplained"]
    assert {w.effect for w in diag.withdrawn} == set(added)
    for w in diag.withdrawn:
        assert w.improvement <= w.threshold
        assert all(k not in diag.parameters for k in EFFECT_KEYS[w.effect])
    out = diag.as_json()
    term = out["discovered_terms"][0]
    assert term["in_parameter_file"] and "sin(" in term["expression"]
    assert term["gap_after"] == pytest.approx(diag.gap_after)
    assert diag.gap_after < diag.unexplained_gap / 3
    assert out["gaps"][-2]["withdrawn"] == diag.withdrawn[-1].effect
    assert set(k for k in diag.parameters if k.startswith("term_")) == set(term["coefficients"])


def _slack_case() -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """A calibration-family record of cable slack (a sweep of drive 2 whose right model leaves
    3 times the noise floor) from its stand and sweep settings, and the parameter file the
    diagnosis starts from (the bundled one with the geometry and the beam as measured)."""
    from stands.cases import KNOWN

    spec = json.loads((DATA / "slack_case.json").read_text())
    nominal = load_params()
    truth = {**nominal, **spec["truth"]}
    columns = sweep_experiment(
        truth,
        spec["drive"],
        duration=spec["duration_s"],
        amplitude=spec["amplitude_a"],
        noise=spec["noise"],
        seed=spec["seed"],
    )
    return columns, {**nominal, **{k: truth[k] for k in KNOWN}}


@pytest.mark.slow
def test_a_slack_model_is_not_unexplained_by_the_drift_its_free_drive_integrates() -> None:
    """A calibration record of cable slack: the right model leaves more than twice the floor
    (the slack drive integrates the current sensor's offset drift, which the floor does not
    hold); with a slackening cable in the model the limit is `FREE_DRIVE_RATIO`, and nothing
    is added after the slack."""
    from cabledamp.diagnosis.locate import FREE_DRIVE_RATIO, UNEXPLAINED_RATIO

    columns, start = _slack_case()
    diag = diagnose(columns, start)
    assert diag.missing_effects == ["cable_slack"]
    assert UNEXPLAINED_RATIO < diag.noise.final_gap_over_floor < FREE_DRIVE_RATIO
    assert diag.noise.ratio_limit == FREE_DRIVE_RATIO


def test_the_record_generators_are_reproducible_from_their_seed() -> None:
    """Both record generators (the calibration family and the independent stand) give the
    same record for the same seed and another record for another seed."""
    from stands.cases import make_case

    def case(seed: int) -> dict[str, np.ndarray]:
        return make_case("coulomb_friction", np.random.default_rng(seed), duration=2.0).columns

    def independent(seed: int) -> dict[str, np.ndarray]:
        rng = np.random.default_rng(seed)
        return stand.make_record(("coulomb_friction",), rng, duration=1.0).columns

    for make in (case, independent):
        first, again, other = make(5), make(5), make(6)
        assert set(first) == set(again) == set(other)
        assert all(np.array_equal(first[k], again[k]) for k in first)
        assert not np.array_equal(first["x_n"], other["x_n"])


def test_thresholds_stand_above_the_calibrated_wrong_improvement() -> None:
    """Every family's threshold is above the largest improvement a wrong candidate reached on
    the calibration records; a scan over a continuum's at twice it at least."""
    from cabledamp.derivation.effects import FIT
    from cabledamp.diagnosis.candidates import CALIBRATED_WRONG_IMPROVEMENT

    for name, spec in FIT.items():
        assert spec.threshold > CALIBRATED_WRONG_IMPROVEMENT, name
        if "continuum" in spec.family:
            assert spec.threshold >= 2 * CALIBRATED_WRONG_IMPROVEMENT, name


def test_the_shortest_record_follows_the_blocks() -> None:
    """The record-length check and its message use one rule, for the number of blocks asked
    for: a record just long enough passes, a shorter one is refused with that length."""
    from cabledamp.core.errors import InputError
    from cabledamp.diagnosis.workflow import check_record, min_duration

    assert min_duration(8) == pytest.approx(5.5)
    for n_blocks in (4, 8, 12):
        shortest = min_duration(n_blocks)
        assert min_duration(n_blocks + 2) > shortest
        for duration, ok in ((shortest + 0.01, True), (shortest - 0.01, False)):
            t = np.arange(0.0, duration, 1e-3)
            cols = {"t": t, "i1": np.sin(t), "i2": np.zeros_like(t), "x_n": np.sin(t)}
            if ok:
                check_record(cols, "r.csv", n_blocks)
                continue
            with pytest.raises(InputError, match=f">= {shortest:g} s"):
                check_record(cols, "r.csv", n_blocks)


@pytest.mark.slow
def test_cli_names_the_effect_writes_the_model_and_generates(tmp_path) -> None:
    """simulate-experiment with a hidden lag, diagnose names it, the gap shrinks, generate runs."""
    truth = load_params()
    for key, factor in (("k_L", 1.15), ("b_M1", 0.8), ("I_2", 1.1), ("k_t2", 0.9)):
        truth[key] *= factor
    truth.update({"T_a1": 2.0e-3, "T_a2": 2.0e-3})
    pfile = tmp_path / "truth.toml"
    pfile.write_text(to_toml(truth))
    i_pre = preload_currents(truth)
    rec = tmp_path / "lag.csv"
    assert (
        main(
            [
                "simulate-experiment",
                "--params",
                str(pfile),
                "--experiment",
                "drive1",
                "--duration",
                "12",
                "--seed",
                "31",
                "--amplitude",
                str(1.1 * abs(i_pre[0])),
                "--out",
                str(rec),
            ]
        )
        == 0
    )
    start = load_params()  # the bundled guess for k_L, b_L and the drives
    sfile = tmp_path / "start.toml"
    sfile.write_text(to_toml(start))
    out_json = tmp_path / "d.json"
    ext = tmp_path / "extended.toml"
    gen = tmp_path / "gen"
    report = tmp_path / "report"
    code = main(
        [
            "diagnose",
            "--data",
            str(rec),
            "--params",
            str(sfile),
            "--json",
            str(out_json),
            "--out-params",
            str(ext),
            "--report",
            str(report),
            "--generate",
            str(gen),
        ]
    )
    assert code == 0
    result = json.loads(out_json.read_text())
    assert result["missing_effect"] == "actuator_lag"
    assert result["gap_after"] < 0.5 * result["gap_before"]
    assert {"missing_effect", "gap_before", "gap_after", "parameters"} <= set(result)
    extended = load_params(ext)
    assert "actuator_lag" in active_effects(extended)
    assert extended["T_a1"] == pytest.approx(2.0e-3, rel=0.25)
    assert (report / "report.md").exists() and (report / "diagnose_time.png").exists()
    assert "T_a1" in (gen / "parameters.toml").read_text()
    # the generated folder builds on its own and its C tests pass on the extended plant
    make = shutil.which("make")
    assert make is not None
    proc = subprocess.run([make, "-C", str(gen), "check"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def _record(tmp_path: Path, **changes: np.ndarray | None) -> Path:
    t = np.arange(0, 8.0, 1e-3)
    cols = {
        "t": t,
        "i1": 2.0 + np.sin(2 * np.pi * 3 * t),
        "i2": np.full_like(t, -1.5),
        "phi1": 0.01 * np.sin(2 * np.pi * 3 * t),
        "phi2": np.zeros_like(t),
        "x": np.zeros_like(t),
        "x_n": 1e-3 * np.sin(2 * np.pi * 3 * t),
    }
    for k, v in changes.items():
        if v is None:
            del cols[k]
        else:
            cols[k] = v
    path = tmp_path / "bad.csv"
    write_record(path, cols)
    return path


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"x_n": None}, "x_n"),
        ({"t": np.arange(0, 3.0, 1e-3)}, "t"),
        ({"i1": np.full(8000, 2.0)}, "i1"),
    ],
)
def test_bad_records_exit_2(tmp_path, capsys, change, field) -> None:
    """A missing column, a record too short for held-out blocks, no excitation: exit 2."""
    if "t" in change:
        n = len(change["t"])
        t = change["t"]
        path = tmp_path / "short.csv"
        cols = {k: np.zeros(n) for k in ("i1", "i2", "phi1", "phi2", "x", "x_n")}
        cols["i1"] = np.sin(t)
        cols["x_n"] = 1e-3 * np.sin(t)
        write_record(path, {"t": t, **cols})
    else:
        path = _record(tmp_path, **change)
    out = tmp_path / "never.json"
    code = main(["diagnose", "--data", str(path), "--json", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and f"'{field}'" in err[0]
    assert not out.exists()


def test_bad_input_in_a_child_process_is_one_line(tmp_path) -> None:
    """The console command: a NaN sample gets one line naming the file and the column."""
    t = np.arange(0, 8.0, 1e-3)
    xn = 1e-3 * np.sin(t)
    xn[100] = np.nan
    path = _record(tmp_path, x_n=xn)
    proc = subprocess.run(
        [sys.executable, "-m", "cabledamp.cli", "diagnose", "--data", str(path)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and "x_n" in lines[0]


@pytest.mark.slow
def test_a_failing_candidate_is_reported_and_the_run_goes_on(monkeypatch) -> None:
    """A candidate whose refit raises (an SVD that does not converge) is ranked as failed;
    the others are refit and the diagnosis completes."""
    from cabledamp.diagnosis import candidates, workflow

    original = candidates.refit_variant

    def flaky(name, *args, **kwargs):
        if name == "measurement_delay":
            raise np.linalg.LinAlgError("SVD did not converge")
        return original(name, *args, **kwargs)

    monkeypatch.setattr(candidates, "refit_variant", flaky)
    params = load_params()
    params["tau_c1"], params["tau_c2"] = 0.03, 0.03
    i_pre = preload_currents(params)
    cols = sweep_experiment(params, 1, duration=8.0, amplitude=abs(i_pre[0]), seed=77)
    start = load_params()
    diag = workflow.diagnose(cols, start, workers=1)
    failed = [c for c in diag.ranking if c.status == "failed"]
    assert [c.name for c in failed] == ["measurement_delay"]
    assert "LinAlgError" in failed[0].note
    assert len(diag.ranking) == len(EFFECT_NAMES)
    assert diag.missing_effect == "coulomb_friction"
    out = diag.as_json()
    assert out["missing_effects"][0] == "coulomb_friction"
    json.dumps(out)  # JSON-ready, NaN as null


def test_an_unforeseen_failure_is_an_internal_error(tmp_path, capsys, monkeypatch) -> None:
    """A fault inside the workflow is not bad input: one line naming it and exit 1; with
    CABLEDAMP_TRACEBACK set the exception itself comes out."""
    from cabledamp.diagnosis import workflow

    def broken(*_args, **_kwargs):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(workflow, "diagnose", broken)
    path = _record(tmp_path)
    monkeypatch.delenv("CABLEDAMP_TRACEBACK", raising=False)
    code = main(["diagnose", "--data", str(path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1, err
    assert "internal error" in err[0] and "ZeroDivisionError" in err[0]
    monkeypatch.setenv("CABLEDAMP_TRACEBACK", "1")
    with pytest.raises(ZeroDivisionError):
        main(["diagnose", "--data", str(path)])


def test_discovered_term_keys_are_checked_and_written() -> None:
    """A discovered-term key names its equation and basis; unknown forms are refused; the
    parameter file round-trips it and the model value adds coefficient x basis to Eq. (1)."""
    from cabledamp.core.errors import InputError
    from cabledamp.derivation import symbols as sy

    params = load_params()
    params["term_drive2__sin37_phi2"] = -0.04
    params["term_beam__abs_xd_n"] = 0.5
    again = validate(tomllib.loads(to_toml(params)), "round trip")
    assert again["term_drive2__sin37_phi2"] == -0.04
    model = build_model(again)
    rates = model.rates()
    extra = rates[sy.phid2] - build_model(load_params()).rates()[sy.phid2]
    coefficient = sp.Symbol("term_drive2__sin37_phi2", real=True)
    assert sp.simplify(extra - coefficient * sp.sin(37 * sy.phi2) / sy.I_2) == 0
    with pytest.raises(InputError):
        validate({**load_params(), "term_drive3__phi1": 1.0}, "bad")


@pytest.mark.slow
def test_a_tracker_nonlinearity_is_written_as_the_x_n_measurement_map(tmp_path) -> None:
    """Only the independent stand's tracker gain error, quadratic and offset: no named effect,
    the x_n measurement's terms confirmed on held-out data and written into the parameter file;
    the quadratic within 5 % of the stand's; simulating the record with that file (the
    project's simulator and the map of the recorded x_n) shrinks the held-out gap of the file
    without the terms at least tenfold; generate takes the file (export-fmu: tests/test_fmu.py)."""
    from cabledamp.diagnosis.scores import held_out_gap
    from cabledamp.numerics.simulate import measured_x_n, simulate

    rec = stand.make_record(("tracker_nonlinearity",), np.random.default_rng(100), duration=10.0)
    diag = diagnose(rec.columns, rec.start, source="independent")
    assert diag.missing_effects == ["unexplained"], (diag.missing_effects, rec.description)
    out = diag.as_json()
    term = out["discovered_terms"][0]
    assert term["equation"] == "x_n measurement" and term["in_parameter_file"]
    keys = sorted(k for k in diag.parameters if k.startswith("term_"))
    assert (
        keys
        == sorted(term["coefficients"])
        == [
            "term_measurement__pow2_x_n",
            "term_measurement__x_n",
        ]
    )
    quadratic = rec.effects["tracker_nonlinearity"]["quadratic"]
    assert diag.parameters["term_measurement__pow2_x_n"] == pytest.approx(quadratic, rel=0.05)
    assert term["gap_after"] == pytest.approx(diag.gap_after)

    path = tmp_path / "extended.toml"
    path.write_text(to_toml(diag.parameters))
    written = validate(tomllib.loads(path.read_text()), str(path))
    data = record.prepare(rec.columns)

    def gap(params: dict[str, float]) -> float:
        traj = simulate(params, data.t, data.u, data.d)
        y = np.column_stack([measured_x_n(build_model(params), params, traj), traj["phi1"]])
        return held_out_gap(record.remove_drift(y, data.fs), data)

    without = {k: v for k, v in written.items() if k not in keys}
    assert gap(written) < 0.1 * gap(without), (gap(written), gap(without))

    assert main(["generate", "--params", str(path), "--out", str(tmp_path / "gen")]) == 0
    header = (tmp_path / "gen" / "cabledamp.h").read_text()
    assert "x_n recorded = term_measurement__pow2_x_n*x_n**2 + term_measurement__x_n*x_n" in header
