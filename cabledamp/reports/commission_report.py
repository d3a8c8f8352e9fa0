"""The commissioning's outputs: OUT/report.md with its figures, and the JSON result."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cabledamp.reports.commission import Commissioning

SIL_REASON = "not run (--no-sil)"


def result_json(c: Commissioning) -> dict[str, Any]:
    """What ``--json`` writes (non-finite numbers become null on writing)."""
    p = c.prediction
    missing = list(c.merged.effects) + (["unexplained"] if c.merged.unexplained else [])
    return {
        "parameters": dict(c.merged.params),
        "missing_effects": missing,
        "effects": c.merged.effects,
        "effects_found_in": {k: list(v) for k, v in c.merged.found_in.items()},
        "merge_rule": c.merged.rule,
        "unexplained_records": list(c.merged.unexplained),
        "identified": c.identified.parameters,
        "std_errors": c.identified.std_errors,
        "records": [
            {
                "source": g.source,
                "missing_effects": list(g.missing_effects),
                "gap_before": g.gap_before,
                "gap_after": g.gap_after,
                "effect_parameters": g.effect_params,
            }
            for g in c.gaps
        ],
        "predicted": {
            "amplitude_n": p.amplitude_n,
            "f_hz": p.f_hz,
            "f_resonance_hz": p.f_resonance_hz,
            "reduction_db": p.reduction_db,
            "beam_m_per_n": p.beam,
            "closed_loop_m_per_n": p.loop,
            "current_demand_a": p.i_peak_a,
            "i_max_a": p.i_max_a,
            "current_noise_at_rest_std_a": list(p.rest_noise_std_a),
            "current_noise_at_rest_max_step_a": p.rest_noise_max_step_a,
        },
        "margins": c.robustness.margins,
        "box": c.robustness.box,
        "box_corners": c.robustness.corners,
        "box_worst_nonlinear": c.robustness.nonlinear,
        "verdict": c.verdict,
        "reasons": c.reasons,
        "notes": c.notes,
        "generated": c.generated,
        "sil": _sil_json(c),
        "pil": _pil_json(c),
        "seconds": c.seconds,
    }


def _sil_json(c: Commissioning) -> dict[str, Any]:
    s = c.sil
    if s is None:
        return {"ran": False, "reason": SIL_REASON}
    return {
        "ran": True,
        "f_hz": s.f_hz,
        "reduction_db": s.reduction_db,
        "predicted_db": s.predicted_db,
        "largest_difference_db": s.largest_difference_db,
        "fmus": [s.plant_fmu, s.controller_fmu],
        "seconds": s.seconds,
    }


def _pil_json(c: Commissioning) -> dict[str, Any]:
    p = c.pil
    if p is None:
        return {"ran": False, "reason": c.pil_reason}
    return {
        "ran": True,
        "target": p.target,
        "passed": p.passed,
        "max_abs_difference": p.max_abs,
        "max_rel_difference": p.max_rel,
        "instructions_per_step": None,
        "stack_bytes": None,
        "not_measured": "instructions per step and stack: benchmarks/bench_targets.py",
        "seconds": p.seconds,
    }


def _pil_lines(c: Commissioning) -> list[str]:
    p = c.pil
    if p is None:
        return [f"- PIL: {c.pil_reason}."]
    lines = [
        f"PIL: the folder's closed-loop harness cross-built for {p.target} and run on QEMU, "
        f"against the x86 reference it carries: {'passed' if p.passed else 'FAILED'}.",
        "",
        "| signal | max abs difference | relative |",
        "| --- | --- | --- |",
    ]
    for k, v in p.max_abs.items():
        lines.append(f"| {k} | {v:.3g} | {p.max_rel[k]:.3g} |")
    lines += ["", "Instructions per step and stack are not measured here."]
    return lines


def _sil_lines(c: Commissioning) -> list[str]:
    s = c.sil
    if s is None:
        return [f"- SIL: {SIL_REASON}."]
    lines = [
        "SIL: the plant FMU of the corrected model and the controller FMU in an FMPy master "
        "loop at T_s (one sample of I/O delay), the same sine tip force.",
        "",
        "| f [Hz] | SIL [dB] | predicted [dB] |",
        "| --- | --- | --- |",
    ]
    for f, a, b in zip(s.f_hz, s.reduction_db, s.predicted_db, strict=True):
        lines.append(f"| {f:.3g} | {a:.1f} | {b:.1f} |")
    lines += ["", f"Largest difference {s.largest_difference_db:.2f} dB ({s.seconds:.0f} s)."]
    return lines


def _damping_figure(c: Commissioning, out: Path) -> Path:
    from cabledamp.reports.plots import plt, save_figure

    p = c.prediction
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.loglog(p.f_hz, p.beam, "o-", label="beam alone (Eq. 28)")
    ax.loglog(p.f_hz, p.loop, "s-", label=f"closed loop, predicted ({p.amplitude_n:g} N)")
    ax.axvline(p.f_resonance_hz, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("f [Hz]")
    ax.set_ylabel("|x_n / w| [m/N]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return save_figure(fig, out / "damping", svg=False)[0]


def _gaps_figure(c: Commissioning, out: Path) -> Path:
    from cabledamp.reports.plots import plt, save_figure

    names = [Path(g.source).name for g in c.gaps]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.bar(x - 0.2, [g.gap_before for g in c.gaps], 0.4, label="identified model")
    ax.bar(x + 0.2, [g.gap_after for g in c.gaps], 0.4, label="with the effects found")
    ax.set_xticks(x, names)
    ax.set_ylabel("held-out gap")
    ax.legend()
    fig.tight_layout()
    return save_figure(fig, out / "gaps", svg=False)[0]


def _f(v: float | None, fmt: str = ".4g") -> str:
    return "-" if v is None or not np.isfinite(v) else format(v, fmt)


def _identification_lines(c: Commissioning) -> list[str]:
    lines = ["| key | identified | std error |", "| --- | --- | --- |"]
    for k, v in c.identified.parameters.items():
        lines.append(f"| `{k}` | {v:.5g} | {_f(c.identified.std_errors.get(k))} |")
    return lines


def _records_lines(c: Commissioning) -> list[str]:
    lines = ["| record | effects named | gap before | gap after |", "| --- | --- | --- | --- |"]
    for g in c.gaps:
        named = ", ".join(g.missing_effects) or "none"
        lines.append(f"| {g.source} | {named} | {g.gap_before:.4f} | {g.gap_after:.4f} |")
    lines.append("")
    if c.merged.effects:
        for name, values in c.merged.effects.items():
            vals = ", ".join(f"`{k}` = {v:.4g}" for k, v in values.items())
            lines.append(f"- `{name}`: {vals} (from {len(c.merged.found_in[name])} record(s))")
        lines.append(f"- rule: {c.merged.rule}")
    else:
        lines.append("- no effect named: the identified model is the corrected model")
    if c.merged.unexplained:
        lines.append(f"- unexplained rest in: {', '.join(c.merged.unexplained)}")
    return lines


def _prediction_lines(c: Commissioning) -> list[str]:
    p = c.prediction
    lines = [
        "| f [Hz] | beam alone [m/N] | closed loop [m/N] | reduction [dB] | current demand [A] |",
        "| --- | --- | --- | --- | --- |",
    ]
    for f, b, a, r, i in zip(p.f_hz, p.beam, p.loop, p.reduction_db, p.i_peak_a, strict=True):
        mark = " (resonance)" if f == p.f_resonance_hz else ""
        lines.append(f"| {f:.3g}{mark} | {b:.3e} | {a:.3e} | {r:.1f} | {i:.3f} |")
    s1, s2 = p.rest_noise_std_a
    lines += [
        "",
        f"Current noise at rest (the sensors of the parameter file): std {1e3 * s1:.2f} mA / "
        f"{1e3 * s2:.2f} mA, largest step {1e3 * p.rest_noise_max_step_a:.2f} mA; "
        f"current limit {p.i_max_a:g} A.",
    ]
    return lines


def _robustness_lines(c: Commissioning) -> list[str]:
    r = c.robustness
    lines = [
        "| loop break | gain margin | phase margin [deg] | delay margin [ms] | disk alpha |",
        "| --- | --- | --- | --- | --- |",
    ]
    for m in r.margins:
        lines.append(
            f"| {m['where']} | {_f(m['gain_margin'])} | {_f(m['phase_margin_deg'], '.1f')} "
            f"| {_f(1e3 * m['delay_margin_s'], '.2f')} | {_f(m['disk_alpha'], '.3f')} |"
        )
    box = ", ".join(f"{k} [{v[0]:.3g}, {v[1]:.3g}]" for k, v in r.box.items())
    lines += [
        "",
        f"Box (relative errors from the identification's standard errors, the effects "
        f"+-50 % about the values found): {box}. {len(r.corners)} corners on the linearized "
        f"stand; worst reduction at the resonance {_f(r.worst_resonance_db, '.1f')} dB, worst "
        f"over 2-15 Hz {_f(r.worst_band_db, '.1f')} dB (negative: below the beam alone).",
    ]
    nl = r.nonlinear
    if nl is not None:
        lines += [
            "",
            f"The worst corner ({nl['case']}) on the nonlinear stand, dry friction included: "
            f"stable {nl['stable']}, {nl['resonance_db']:.1f} dB at the resonance, "
            f"{nl['band_db']:.1f} dB worst over 2-15 Hz, "
            f"{'all criteria met' if nl['passed'] else 'missed: ' + ', '.join(nl['failing'])}.",
        ]
    return lines


def write_report(c: Commissioning, out: Path) -> Path:
    """OUT/report.md with the damping and gap figures."""
    from cabledamp.core.fileio import write_atomic

    damping = _damping_figure(c, out)
    gaps = _gaps_figure(c, out)
    lines = [
        "# Commissioning report",
        "",
        f"Records: {', '.join(c.sources)}. Verdict: **{c.verdict}**.",
        "",
        *[f"- {r}" for r in c.reasons],
        "",
        "## Identification (Secs. 2.1.2-2.1.3)",
        "",
        *_identification_lines(c),
        "",
        "## Diagnosis of each record",
        "",
        *_records_lines(c),
        "",
        f"![gaps]({gaps.name})",
        "",
        "## Predicted damping",
        "",
        f"The corrected nonlinear model with its effects, in closed loop with the embedded "
        f"controller (T_s, the I/O delay as designed, the sensors' quantization), a sine tip "
        f"force of {c.prediction.amplitude_n:g} N at each frequency, against the beam alone.",
        "",
        *_prediction_lines(c),
        "",
        f"![damping]({damping.name})",
        "",
        "## Margins and box",
        "",
        *_robustness_lines(c),
        "",
        "## Generated folder",
        "",
        f"`{c.generated['folder']}` ({c.generated['precision']} precision), content hash "
        f"`{c.generated['content_hash']}`; `cabledamp generate --check --params "
        f"{Path(c.generated['folder']).parent / 'parameters.toml'} --out {c.generated['folder']}` "
        "checks it.",
        "",
        "## Software and processor in the loop",
        "",
        *_sil_lines(c),
        "",
        *_pil_lines(c),
        "",
        "## Notes",
        "",
        *([f"- {n}" for n in c.notes] or ["- none"]),
        "",
        f"({c.seconds:.0f} s)",
        "",
    ]
    path = out / "report.md"
    write_atomic(path, "\n".join(lines))
    return path
