"""The paper-checks section of the ``cabledamp run`` report.

`checks_section(params, outdir)` runs check-appendix, the modal table and the geometry
calibration and returns Markdown; it writes ``check_appendix.json``, ``check_appendix.md``,
``modes.json`` and ``calibration.json`` into ``outdir``.
"""

from __future__ import annotations

from pathlib import Path

from cabledamp.core.fileio import write_atomic, write_json
from cabledamp.core.params import Params
from cabledamp.derivation.appendix_check import check
from cabledamp.derivation.modes import modal_table
from cabledamp.identification.calibration import calibrate
from cabledamp.reports.appendix import appendix_markdown

TITLES = {
    "beam": "beam alone (28)",
    "position_mode": "position mode (31)",
    "torque_mode": "torque mode (35)",
}


def checks_section(params: Params, outdir: Path) -> str:
    """Markdown: appendix verdicts, sign-convention finding, modal table, calibration residuals."""
    outdir = Path(outdir)
    result = check(params)
    write_json(outdir / "check_appendix.json", result.as_dict())
    write_atomic(outdir / "check_appendix.md", appendix_markdown(result))
    table = modal_table(params)
    write_json(outdir / "modes.json", table)
    cal = calibrate(params, starts=8)
    write_json(outdir / "calibration.json", cal.as_dict())
    lines = [
        appendix_markdown(result, level=3),
        "### Modal table",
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
        "### Geometry calibration (paper targets, Sec. 3)",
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
