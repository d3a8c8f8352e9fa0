"""The paper-checks section of the ``cabledamp run`` report.

`checks_section(params, outdir)` runs check-appendix, the modal table and the geometry
calibration and returns Markdown; it writes ``check_appendix.json``, ``check_appendix.md``,
``modes.json`` and ``calibration.json`` into ``outdir``.
"""

from __future__ import annotations

from pathlib import Path

from cabledamp.core.fileio import write_atomic, write_json
from cabledamp.core.params import Params
from cabledamp.derivation.appendix_check import CheckResult, check
from cabledamp.derivation.modes import modal_table
from cabledamp.identification.calibration import calibrate

TITLES = {
    "beam": "beam alone (28)",
    "position_mode": "position mode (31)",
    "torque_mode": "torque mode (35)",
}


def format_number(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"


def appendix_markdown(result: CheckResult, show_all: bool = False) -> str:
    """The verdicts as Markdown (mismatches with printed, derived, difference, relative error)."""
    d = result.as_dict()
    summ = d["summary"]
    lines = [
        "## Paper check (check-appendix)",
        "",
        f"{summ['items']} printed items compared exactly with the derivation: "
        f"{summ['match']} match, {summ['mismatch']} mismatch.",
        "",
        "| item | where | status | printed | derived | difference | rel. error |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for v in result.coefficients + result.matrices + result.equations:
        if v.match and not show_all and v not in result.coefficients:
            continue
        diff = "" if v.match else f"`{v.difference}`"
        lines.append(
            f"| {v.item} | {v.where} | {'match' if v.match else '**mismatch**'} | "
            f"`{v.printed}` | `{v.derived}` | {diff} | "
            f"{'' if v.match else format_number(v.relative_error)} |"
        )
    notes = [f"- {v.where} {v.item}: {v.note}" for v in result.mismatches() if v.note]
    if notes:
        lines += ["", *notes]
    ident = d["identification"]
    cols16 = ", ".join(f"{k} {c['status']}" for k, c in ident["eq16"]["columns"].items())
    lines += [
        "",
        "### Identification matrices",
        "",
        f"- Eq. (16): columns U, V1, V2 "
        f"{cols16}; "
        f"rank printed {ident['eq16']['rank_printed']}, derived {ident['eq16']['rank_derived']}.",
        "- Eq. (21): "
        + "; ".join(
            f"{k} {c['status']}"
            + (
                ""
                if c["status"] == "match"
                else f" (printed {c['printed']}, derived {c['derived']})"
            )
            for k, c in ident["eq21"]["columns"].items()
        )
        + f"; rank printed {ident['eq21']['rank_printed']}, derived "
        f"{ident['eq21']['rank_derived']}. {ident['eq21']['note']}.",
        "",
        "### Sign convention of Eq. (3)",
        "",
        d["linearization"]["finding"],
        "",
    ]
    eff = d["effects_at_parameters"]
    lines += ["### Effect on the torque-mode modes at the parameters", ""]
    lines += ["| source | modes (f_hz / zeta) |", "| --- | --- |"]
    for k, modes in eff.items():
        txt = ", ".join(f"{m['f_hz']:.2f} / {m['zeta']:.3f}" for m in modes)
        lines.append(f"| {k} | {txt} |")
    return "\n".join(lines) + "\n"


def checks_section(params: Params, outdir: Path) -> str:
    """Markdown: appendix verdicts, sign-convention finding, modal table, calibration residuals."""
    outdir = Path(outdir)
    result = check(params)
    write_json(outdir / "check_appendix.json", result.as_dict())
    md_check = appendix_markdown(result)
    write_atomic(outdir / "check_appendix.md", md_check)
    table = modal_table(params)
    write_json(outdir / "modes.json", table)
    cal = calibrate(params, starts=8)
    write_json(outdir / "calibration.json", cal.as_dict())
    lines = [
        md_check,
        "## Modal table",
        "",
        f"Convention: {table['convention']}.",
        "",
        "| configuration | f [Hz] | zeta |",
        "| --- | --- | --- |",
    ]
    for key, title in TITLES.items():
        for m in table[key]:
            lines.append(f"| {title} | {m['f_hz']:.4f} | {m['zeta']:.4g} |")
    lines += [
        "",
        "## Geometry calibration (paper targets, Sec. 3)",
        "",
        "| configuration | f target | f | df [Hz] | zeta target | zeta |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in cal.residuals:
        lines.append(
            f"| {r['configuration']} | {r['f_target']} | {r['f_hz']:.4f} | "
            f"{r['df_hz']:.2e} | {r['zeta_target']} | {r['zeta']:.4f} |"
        )
    geo = ", ".join(f"{k} = {v:.4g} m" for k, v in cal.geometry.items())
    lines += [
        "",
        f"Calibrated geometry (from the parameters' r, r_1, r_2, y_n): {geo}. "
        f"{cal.notes[0]}; {cal.notes[1]}.",
        "",
    ]
    return "\n".join(lines)
