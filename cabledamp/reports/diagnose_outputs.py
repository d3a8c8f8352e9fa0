"""What ``cabledamp diagnose`` prints and writes, for either workflow: the printed lines, and
the files (`write_outputs`: the extended parameter file, the report, the generated code of the
extended model, the JSON result)."""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cabledamp.core.fileio import write_atomic, write_json
from cabledamp.core.params import Params
from cabledamp.derivation.parameters import to_toml, validate
from cabledamp.diagnosis.loop_damping import Damping
from cabledamp.diagnosis.loop_record import CHANNELS
from cabledamp.diagnosis.loop_workflow import LoopDiagnosis
from cabledamp.diagnosis.result import Diagnosis, DiagnosisResult


@dataclass(frozen=True)
class Outputs:
    """The files a diagnosis is written to (None: not written)."""

    json: str | None = None
    out_params: str | None = None
    report: str | None = None
    generate: str | None = None


def header(diag: DiagnosisResult, data: str, controller: str | None = None) -> str:
    """The first line of the extended parameter file: the command and its result."""
    loop = f" --controller {controller}" if controller else ""
    names = ", ".join(diag.missing_effects) or "none"
    return (
        f"cabledamp diagnose --data {data}{loop}: missing effects {names}, "
        f"held-out gap {diag.gap_before:.4f} -> {diag.gap_after:.4f}"
    )


def generate_extended(parameters: Params, head: str, out: str | Path) -> str:
    """The generated folder of the extended model (`cabledamp.codegen.generate.generate`,
    as ``cabledamp generate --params EXTENDED --out DIR`` writes it: the parameter set as its
    file holds it); the line ``generate`` prints."""
    from cabledamp.codegen.generate import generate
    from cabledamp.codegen.sources import Options

    text = to_toml(parameters, header=head)
    params = validate(tomllib.loads(text), "the extended parameter set")
    folder = Path(out)
    result = generate(params, folder, Options())
    state = "written" if result.written else "already up to date"
    return f"{folder}: {len(result.files)} files {state} (content hash {result.content_hash})"


def write_outputs(
    diag: DiagnosisResult,
    outputs: Outputs,
    head: str,
    report: Callable[[Path], Path],
    extra: dict[str, Any] | None = None,
) -> list[str]:
    """The extended parameter file, the report (written by ``report``), the generated code
    and the JSON result (``diag.as_json()`` with ``extra`` and the files written); the lines
    to print."""
    result = {**diag.as_json(), **(extra or {})}
    lines = []
    if outputs.out_params:
        write_atomic(outputs.out_params, to_toml(diag.parameters, header=head))
        result["parameter_file"] = outputs.out_params
    if outputs.report:
        result["report"] = str(report(Path(outputs.report)))
        lines.append(f"report: {result['report']}")
    if outputs.generate:
        lines.append(generate_extended(diag.parameters, head, outputs.generate))
        result["generated"] = outputs.generate
    write_json(outputs.json, result)
    return lines


def open_loop_lines(diag: Diagnosis) -> list[str]:
    """The rounds, the missing effects, the gaps and the noise floor, the effects' values,
    the unexplained rest and the discovered terms, as ``diagnose`` prints them."""
    out = []
    for k, st in enumerate(diag.steps, start=1):
        label = " + ".join(st.effects) or "paper model"
        out.append(f"round {k}: candidates added to {label} (held-out gap {st.gap:.4f})")
        out.append(
            f"  {'candidate':<20} {'held-out gap':>12} {'improvement':>12} {'threshold':>10}"
        )
        for c in st.ranking:
            note = "passes" if c.passes else (c.note or "")
            if c.status == "failed":
                out.append(f"  {c.name:<20} {'failed':>12} {'':>12} {c.threshold:>10.2f}  {note}")
                continue
            out.append(
                f"  {c.name:<20} {c.gap:>12.4f} {c.improvement:>+12.3f} "
                f"{c.threshold:>10.2f}  {note}"
            )
    final = diag.final
    out.append(f"\nmissing effects: {', '.join(diag.missing_effects) or 'none'}")
    out.append("held-out gap (x_n): " + " -> ".join(f"{g['gap']:.4f}" for g in diag.gap_sequence()))
    out.append(f"noise floor of this record: {diag.noise.gap_floor:.4f}")
    for key, v in final.effect_params.items():
        err = f" +/- {final.std[key]:.2g}" if key in final.std else ""
        out.append(f"  {key} = {v:.5g}{err}")
    if diag.rest is not None:
        bands = ", ".join(f"{a:.1f}-{b:.1f} Hz" for a, b in diag.rest.frequency_bands_hz)
        out.append(f"unexplained rest: in the {diag.rest.equation} equation; {bands or '-'}")
        out.append(f"  gap with the named effects {diag.unexplained_gap:.4f}")
    for t in diag.discovered:
        if t.failed:
            out.append(f"term search failed: {t.failed}")
            continue
        where = "in the parameter file" if t.in_parameter_file else "reported only"
        out.append(f"discovered term ({t.equation}): {t.expression}")
        out.append(f"  held-out gap {t.gap_after:.4f} ({where})")
    return out


def damping_lines(curves: tuple[Damping, ...] | list[Damping]) -> list[str]:
    """|x_n/w| of the record and the models: peak and mean, one line each."""
    out = ["|x_n/w| (dB re 1 m/N): peak in 0.5-20 Hz, mean over 2-15 Hz"]
    for d in curves:
        out.append(f"  {d.label:<34} {d.peak_db:7.1f} at {d.peak_hz:5.2f} Hz {d.mean_db:8.1f}")
    return out


def closed_loop_lines(diag: LoopDiagnosis, folder: Path) -> list[str]:
    """The loop, the record's noise floor, the rounds, the missing effects, the gaps and
    scores, the fitted values and the damping, as ``diagnose --controller`` prints them."""
    ctrl = diag.ctrl
    out = [
        f"closed loop with the controller of {folder} (Ts {ctrl.Ts * 1e3:g} ms, "
        f"{ctrl.n_delay} sample(s) of I/O delay)"
    ]
    floors = "  ".join(f"{c} {g:.3f}" for c, g in zip(CHANNELS, diag.noise.gap_floor, strict=True))
    out.append(f"noise floor of this record (held-out gap per channel): {floors}")
    for k, rnd in enumerate(diag.rounds, start=1):
        out.append(f"round {k}: {rnd.header()}")
        out.append(f"  {'candidate':<20} {'score':>8} {'improvement':>12}")
        for name, score, gain, verdict in rnd.rows():
            out.append(f"  {name:<20} {score:>8} {gain:>12}  {verdict}")
    out.append(f"\nmissing effects: {', '.join(diag.missing_effects) or 'none'}")
    out.append(f"held-out gap (x_n): {diag.gap_before:.4f} -> {diag.gap_after:.4f}")
    out.append(
        f"held-out score (1 = the record's noise): {diag.baseline.score:.3f} -> "
        f"{diag.final.score:.3f}"
    )
    for key in diag.final.free:
        err = f" +/- {diag.final.std[key]:.2g}" if key in diag.final.std else ""
        out.append(f"  {key} = {diag.final.params[key]:.5g}{err}")
    out.extend(damping_lines(diag.damping))
    return out
