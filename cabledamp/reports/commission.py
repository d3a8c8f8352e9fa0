"""Commissioning a stand: its records in, a checked controller folder and a prediction out.

The steps, each a function with a typed result: identify k_L, b_L and the drives
(Secs. 2.1.2-2.1.3, Eqs. (14)-(23)) with their standard errors; diagnose every record against
the identified model and merge the effects found into the corrected model; design the embedded
controller for it (Sec. 4, the design of `design_embedded_controller`: current-loop lag and
I/O delay taken into the design model, dry friction not compensated); margins and a box built
from the identification's standard errors and the effects' parameters; generate the C folder;
predict |x_n/w| of the corrected nonlinear model (Eqs. (1)-(6) with its effects) in closed
loop with the controller against the beam alone (Eq. 28).
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cabledamp.core.params import Params

Progress = Callable[[str], None]

CRITERIA_DB = {"resonance": 20.0, "5 Hz": 10.0, "15 Hz": 10.0}  # reductions the stand needs
MIN_GAIN_MARGIN = 2.0  # factor (6 dB) at every loop break
MIN_PHASE_MARGIN_DEG = 30.0
SETTLE_S = 1.0  # s of each sine run before its amplitude is fitted
FIT_S = 1.0  # s fitted at least (two periods at the lowest frequencies)
FRICTION_NOTE = (
    "dry friction is not compensated by the design (a torque -tau_c sign(phi_dot) has no "
    "linear model to design against); its effect is in the prediction and the box"
)


def _quiet(_msg: str) -> None:
    return None


@dataclass(frozen=True)
class Settings:
    """What the commissioning is asked for besides the records."""

    precision: str = "double"
    amplitude_n: float = 2.0  # N, the sine tip force of the prediction
    f_hz: tuple[float, ...] = (0.5, 1.0, 2.0, 5.0, 10.0, 15.0, 20.0)  # the resonance is added
    k_sigma: float = 3.0  # the box: +- k_sigma standard errors
    n_blocks: int = 8  # of each diagnosis
    sil: bool = True  # the FMUs in an FMPy loop at 5 Hz, the resonance and 15 Hz
    pil: bool = True  # the harness on a Cortex-M target under QEMU, where the tools are
    target: str | None = None  # default: the M7 for double, the M4F for single


@dataclass(frozen=True)
class Identified:
    """The identified cable and drive values (Eqs. (14)-(23)) in the parameter set."""

    parameters: dict[str, float]
    std_errors: dict[str, float | None]
    params: Params
    notes: tuple[str, ...]


@dataclass(frozen=True)
class RecordGap:
    """One record's diagnosis: the effects named, the gap before and after."""

    source: str
    missing_effects: tuple[str, ...]
    gap_before: float
    gap_after: float
    effect_params: dict[str, Any]


@dataclass(frozen=True)
class Merged:
    """The corrected model: the identified set with the effects of every record."""

    params: Params
    effects: dict[str, dict[str, Any]]  # name -> its keys, averaged over the records naming it
    found_in: dict[str, tuple[str, ...]]  # name -> the records that named it
    unexplained: tuple[str, ...]  # records with a rest none of the effects explains
    rule: str


@dataclass(frozen=True)
class Robustness:
    """Margins at each loop break and the box's corners on the linearized stand."""

    margins: list[dict[str, Any]]
    box: dict[str, list[float]]
    corners: list[dict[str, Any]]
    worst_resonance_db: float | None
    worst_band_db: float | None
    nonlinear: dict[str, Any] | None = None  # the worst corner on the nonlinear stand


@dataclass(frozen=True)
class Prediction:
    """|x_n/w| of the corrected nonlinear model in closed loop and of the beam alone."""

    amplitude_n: float
    f_hz: list[float]
    f_resonance_hz: float
    beam: list[float]  # m/N
    loop: list[float]  # m/N
    reduction_db: list[float]
    i_peak_a: list[float]  # largest |i - i_pre| of either drive in each run, A
    i_max_a: float
    rest_noise_std_a: tuple[float, float]
    rest_noise_max_step_a: float

    def at(self, f_hz: float) -> float:
        """The reduction at the grid frequency nearest f_hz."""
        k = int(np.argmin(np.abs(np.asarray(self.f_hz) - f_hz)))
        return self.reduction_db[k]


@dataclass
class Commissioning:
    """Everything the report, the JSON and the tests read."""

    sources: list[str]
    settings: Settings
    identified: Identified
    gaps: list[RecordGap]
    merged: Merged
    robustness: Robustness
    prediction: Prediction
    generated: dict[str, Any]
    verdict: str
    reasons: list[str]
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0
    sil: Any = None  # `commission_sil.SilResult` when it ran
    pil: Any = None  # `commission_pil.PilResult` when it ran
    pil_reason: str = ""  # why it did not


def identify_stand(records: list[Any], params: Params) -> Identified:
    """k_L, b_L, I_i, b_Mi, k_ti from the records (Secs. 2.1.2-2.1.3)."""
    from cabledamp.identification.cable_drive import identified_params, identify

    result = identify(records, params)
    return Identified(
        dict(result.parameters),
        dict(result.std_errors),
        identified_params(params, result),
        tuple(result.notes),
    )


def diagnose_records(
    records: list[Any], sources: list[str], params: Params, n_blocks: int, progress: Progress
) -> list[RecordGap]:
    """The open-loop discrepancy workflow on each record against the identified model."""
    from cabledamp.derivation.effects import EFFECT_KEYS
    from cabledamp.diagnosis.workflow import diagnose

    out = []
    for k, (rec, src) in enumerate(zip(records, sources, strict=True)):
        progress(f"diagnose {k + 1}/{len(records)}: {Path(src).name}")
        diag = diagnose(rec.columns, params, src, _quiet, n_blocks)
        names = tuple(diag.missing_effects)
        keys = {
            key: diag.parameters[key]
            for name in names
            for key in EFFECT_KEYS.get(name, ())
            if key in diag.parameters
        }
        out.append(RecordGap(src, names, float(diag.gap_before), float(diag.gap_after), keys))
    return out


def merge_effects(params: Params, gaps: list[RecordGap]) -> Merged:
    """The identified set with every effect named in a record; an effect's parameters are the
    mean over the records that name it (a switch is on when any record turns it on)."""
    from cabledamp.derivation.effects import EFFECT_KEYS

    effects: dict[str, dict[str, Any]] = {}
    found_in: dict[str, list[str]] = {}
    for gap in gaps:
        for name in gap.missing_effects:
            if name in EFFECT_KEYS:
                found_in.setdefault(name, []).append(gap.source)
    for name, sources in found_in.items():
        values: dict[str, Any] = {}
        for key in EFFECT_KEYS[name]:
            seen = [g.effect_params[key] for g in gaps if g.source in sources]
            seen = [v for v in seen if v is not None]
            if not seen:
                continue
            if isinstance(seen[0], bool):
                values[key] = any(seen)
            else:
                values[key] = float(np.mean([float(v) for v in seen]))
        effects[name] = values
    corrected = dict(params)
    for values in effects.values():
        corrected.update(values)
    unexplained = tuple(g.source for g in gaps if "unexplained" in g.missing_effects)
    rule = "an effect's parameters are the mean over the records that name it"
    return Merged(corrected, effects, {k: tuple(v) for k, v in found_in.items()}, unexplained, rule)


def effect_box(ident: Identified, effects: dict[str, dict[str, Any]], k_sigma: float) -> Any:
    """The box: +- k_sigma standard errors of k_L, I_i, k_ti (`box_from_identification`);
    the current-loop lag and the dry friction +- 50 % about the values found (none: zero);
    the delay as designed."""
    from cabledamp.control.robustness import Box, box_from_identification

    lag = effects.get("actuator_lag", {})
    T_a = max((float(v) for v in lag.values()), default=0.0)
    fric = effects.get("coulomb_friction", {})
    tau = max((float(v) for v in fric.values()), default=0.0)
    base = Box(extra_delay=(0, 0), T_a=(0.5 * T_a, 1.5 * T_a), tau_c=(0.5 * tau, 1.5 * tau))
    table = {"parameters": ident.parameters, "std_errors": ident.std_errors}
    return box_from_identification(table, base, k_sigma, "identification")


def _worst_nonlinear(
    ctrl: Any, params: Params, cases: list[Any], rows: list[dict[str, Any]], amplitude: float
) -> dict[str, Any]:
    """The corner with the least linear reduction over 2-15 Hz (an unstable one first) on the
    nonlinear stand (`nonlinear_check`: its dry friction included), at ``amplitude`` N."""
    from cabledamp.control import robustness as rb

    def key(k: int) -> tuple[bool, float]:
        r = rows[k]
        return (r["rho"] < 1.0, -r.get("worst_band_db", float("inf")))

    case = cases[min(range(len(cases)), key=key)]
    out = rb.nonlinear_check(ctrl, params, case, sine_amp=amplitude)
    return {
        "case": case.name,
        "stable": out.stable,
        "resonance_db": out.resonance_db,
        "band_db": out.band_db,
        "passed": out.passed,
        "failing": out.failing(),
    }


def check_robustness(
    ctrl: Any, params: Params, box: Any, progress: Progress, amplitude: float = 2.0
) -> Robustness:
    """Margins (`all_margins`), every corner of the box on the linearized stand and the worst
    of them on the nonlinear stand."""
    from cabledamp.control import robustness as rb

    margins = [m.as_dict() for m in rb.all_margins(ctrl)]
    rows = []
    cases = rb.corners(box)
    for k, case in enumerate(cases):
        progress(f"box corner {k + 1}/{len(cases)}")
        rows.append({"case": case.name, **rb.linear_check(ctrl, params, case)})
    res = [r["at_resonance_db"] for r in rows if "at_resonance_db" in r]
    band = [r["worst_band_db"] for r in rows if "worst_band_db" in r]
    unstable = any(r["rho"] >= 1.0 for r in rows)
    progress("box: the worst corner on the nonlinear stand")
    return Robustness(
        margins,
        box.as_dict(),
        rows,
        None if unstable or not res else float(max(res)),
        None if unstable or not band else float(max(band)),
        _worst_nonlinear(ctrl, params, cases, rows, amplitude),
    )


def frequency_grid(params: Params, settings: Settings) -> tuple[list[float], float]:
    """The prediction's frequencies (the settings' and the beam's resonance, Eq. 28)."""
    from cabledamp.control.frequency import beam_resonance_hz

    f_res = float(beam_resonance_hz(params))
    grid = sorted({float(f) for f in settings.f_hz if abs(f - f_res) > 1e-3} | {f_res})
    return grid, f_res


def sine_amplitude(
    params: Params, ctrl: Any, f_hz: float, amplitude: float, model: Any = None
) -> tuple[float, float]:
    """|x_n/w| and the largest |i - i_pre| of a steady sine tip force on the nonlinear loop
    (`simulate_embedded`: the controller at T_s, the I/O delay as designed, the sensors'
    quantization), after `SETTLE_S` s."""
    from cabledamp.control import closed_loop as cl
    from cabledamp.core.sensors import Sensors

    seconds = SETTLE_S + max(FIT_S, 2.0 / f_hz)
    n = int(round(seconds / ctrl.Ts))
    lag = [float(params[k]) for k in ("T_a1", "T_a2") if k in params]
    sub = max(4, int(np.ceil(ctrl.Ts / min(lag)))) if lag else 4

    def w(t: np.ndarray) -> np.ndarray:
        return amplitude * np.sin(2 * np.pi * f_hz * t)

    res = cl.simulate_embedded(
        params, ctrl, n, w, substeps=sub, model=model, meas_steps=Sensors.of(params).steps
    )
    amp = abs(cl.sine_response(res.t, res.x_n, f_hz, SETTLE_S)) / amplitude
    late = res.t >= SETTLE_S
    i_peak = float(np.max(np.abs(res.u[late] - np.asarray(ctrl.u_pre)[None, :])))
    return float(amp), i_peak


def predict(params: Params, ctrl: Any, settings: Settings, progress: Progress) -> Prediction:
    """The corrected model's damping over the grid, the current demand and the current noise
    at rest (`sensor_study.rest_noise`)."""
    from cabledamp.control.frequency import beam_frf
    from cabledamp.control.sensor_study import rest_noise
    from cabledamp.derivation.effects import build_model

    grid, f_res = frequency_grid(params, settings)
    model = build_model(params)
    beam = np.abs(beam_frf(params, np.asarray(grid)))
    loop, peaks = [], []
    for f in grid:
        progress(f"predict: sine at {f:.3g} Hz")
        amp, peak = sine_amplitude(params, ctrl, f, settings.amplitude_n, model)
        loop.append(amp)
        peaks.append(peak)
    progress("predict: current noise at rest")
    rest = rest_noise(params, ctrl)
    red = [float(20 * np.log10(b / a)) for b, a in zip(beam, loop, strict=True)]
    return Prediction(
        settings.amplitude_n,
        grid,
        f_res,
        [float(b) for b in beam],
        loop,
        red,
        peaks,
        float(ctrl.limits["i_max"]),
        rest.std_a,
        rest.max_step_a,
    )


def verdict(pred: Prediction, rob: Robustness) -> tuple[str, list[str]]:
    """ "meets" or "does not meet", with the reasons: the reductions at the resonance, 5 and
    15 Hz and the margins at every loop break."""
    reasons = []
    for label, need in CRITERIA_DB.items():
        f = pred.f_resonance_hz if label == "resonance" else float(label.split()[0])
        got = pred.at(f)
        word = "met" if got >= need else "missed"
        reasons.append(f"{word}: {got:.1f} dB at {label} ({f:.2f} Hz), needs >= {need:g} dB")
    for m in rob.margins:
        gm, pm = m["gain_margin"], m["phase_margin_deg"]
        ok = gm >= MIN_GAIN_MARGIN and pm >= MIN_PHASE_MARGIN_DEG
        reasons.append(
            f"{'met' if ok else 'missed'}: margins at {m['where']}: gain {gm:.3g}, phase "
            f"{pm:.1f} deg (needs >= {MIN_GAIN_MARGIN:g} and >= {MIN_PHASE_MARGIN_DEG:g} deg)"
        )
    nl = rob.nonlinear
    if nl is not None:
        word = "met" if nl["passed"] else "missed"
        why = f" ({', '.join(nl['failing'])})" if nl["failing"] else ""
        reasons.append(
            f"{word}: the box's worst corner on the nonlinear stand{why}: {nl['resonance_db']:.1f} "
            f"dB at the resonance, {nl['band_db']:.1f} dB worst over 2-15 Hz"
        )
    if max(pred.i_peak_a) >= pred.i_max_a:
        reasons.append(f"missed: the current demand reaches the limit {pred.i_max_a:g} A")
    meets = all(r.startswith("met") for r in reasons)
    return ("meets" if meets else "does not meet"), reasons


def write_parameters(path: Path, merged: Merged, sources: list[str]) -> Params:
    """OUT/parameters.toml, read back (what ``generate --check --params`` reads)."""
    from cabledamp.core.fileio import write_atomic
    from cabledamp.derivation.parameters import load_params, to_toml

    found = ", ".join(merged.effects) or "none"
    head = f"the corrected model of the stand, by cabledamp commission from {', '.join(sources)}"
    write_atomic(path, to_toml(merged.params, header=f"{head}; effects: {found}"))
    return load_params(path)


def commission(
    record_paths: list[str],
    params: Params,
    out: Path,
    settings: Settings | None = None,
    progress: Progress = _quiet,
) -> Commissioning:
    """The whole commissioning of a stand (see the module docstring); writes OUT/."""
    from cabledamp.codegen.generate import generate
    from cabledamp.codegen.sources import PRECISIONS, Options
    from cabledamp.control.embedded import design_embedded_controller
    from cabledamp.core.errors import InputError
    from cabledamp.core.records import read_record

    settings = settings or Settings()
    if settings.target not in (None, "cortex-m7", "cortex-m4"):
        raise InputError("commission", "target", "must be cortex-m7 or cortex-m4")
    if settings.precision not in PRECISIONS:
        raise InputError("commission", "precision", f"must be one of {', '.join(PRECISIONS)}")
    t0 = time.perf_counter()
    records = [read_record(p) for p in record_paths]
    progress(f"identify: Eqs. (14)-(23) on {len(records)} record(s)")
    ident = identify_stand(records, params)
    gaps = diagnose_records(records, record_paths, ident.params, settings.n_blocks, progress)
    merged = merge_effects(ident.params, gaps)
    out.mkdir(parents=True, exist_ok=True)
    corrected = write_parameters(out / "parameters.toml", merged, record_paths)
    progress("design: the embedded controller for the corrected model")
    ctrl = design_embedded_controller(corrected)
    box = effect_box(ident, merged.effects, settings.k_sigma)
    rob = check_robustness(ctrl, corrected, box, progress, settings.amplitude_n)
    progress("generate: the C folder")
    gen = generate(corrected, out / "generated", Options(precision=settings.precision))
    pred = predict(corrected, ctrl, settings, progress)
    word, reasons = verdict(pred, rob)
    sil = None
    if settings.sil:
        from cabledamp.reports.commission_sil import run_sil

        progress("software in the loop: plant and controller FMUs")
        freqs = [5.0, pred.f_resonance_hz, 15.0]
        sil = run_sil(
            corrected, ctrl, out / "fmu", freqs, [pred.at(f) for f in freqs], settings.amplitude_n
        )
    notes = [n for n in ident.notes]
    if "coulomb_friction" in merged.effects:
        notes.append(FRICTION_NOTE)
    if merged.unexplained:
        notes.append(f"a rest no named effect explains remains in: {', '.join(merged.unexplained)}")
    pil, pil_reason = _pil(out / "generated", settings, progress)
    return Commissioning(
        list(record_paths),
        settings,
        ident,
        gaps,
        merged,
        rob,
        pred,
        {
            "folder": str(gen.out_dir),
            "content_hash": gen.content_hash,
            "precision": settings.precision,
        },
        word,
        reasons,
        notes,
        time.perf_counter() - t0,
        sil,
        pil,
        pil_reason,
    )


def _pil(folder: Path, settings: Settings, progress: Progress) -> tuple[Any, str]:
    """The processor-in-the-loop run, or why it was not run."""
    from cabledamp.reports.commission_pil import default_target, missing_tools, run_pil

    if not settings.pil:
        return None, "not run (--no-pil)"
    missing = missing_tools()
    if missing:
        return None, f"not run: {', '.join(missing)} not installed"
    target = settings.target or default_target(settings.precision)
    progress(f"processor in the loop: the harness on {target} (QEMU)")
    try:
        return run_pil(folder, target), ""
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as exc:
        return None, f"not run: the cross build failed ({exc})"
