"""``cabledamp run``: the main job on the bundled defaults (or --params).

Derive the model and check the paper, design the controllers, generate the C, compile and test
it, and write a report with plots (``--out DIR``, default ``cabledamp-report``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cabledamp.commands.common import (
    OUTPUT_DIR,
    add_json_option,
    add_params_option,
    add_path_option,
    params_from,
    warn,
    write_json,
)
from cabledamp.reports.assemble import (
    SECTIONS,
    assemble,
    claims_markdown,
    run_section,
    write_report,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    add_json_option(parser)
    add_path_option(
        parser, "--out", OUTPUT_DIR, default="cabledamp-report", metavar="DIR", help="report folder"
    )


def _calibration_doubts(outdir: Path, params: dict[str, float]) -> list[str]:
    """The geometry calibration of the report (calibration.json): residuals, plausibility."""
    import json

    from cabledamp.commands.calibrate_geometry import geometry_doubts

    try:
        cal = json.loads((outdir / "calibration.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    out = geometry_doubts(cal.get("geometry", {}), params)
    f_tol, z_tol = cal["tolerances"]["f_hz"], cal["tolerances"]["zeta"]
    worst = max(
        (max(abs(r["df_hz"]) / f_tol, abs(r["dzeta"]) / z_tol) for r in cal["residuals"]),
        default=0.0,
    )
    if worst > 1.0:
        out.append(
            f"the report's geometry calibration misses the paper's eigenfrequencies by "
            f"{worst:.3g} x the stated precision for this parameter set"
        )
    return out


def run(args: argparse.Namespace) -> int:
    """Run every stage, print progress, write DIR/report.md."""
    from rich.console import Console

    params = params_from(args)
    outdir = Path(args.out)
    outdir.mkdir(parents=True, exist_ok=True)
    console = Console(stderr=True)
    results = []
    for title, module, function in SECTIONS:
        with console.status(f"{title} ..."):
            res = run_section(title, module, function, params, outdir)
        console.print(f"[green]done[/green] {title} ({res.seconds:.1f} s)")
        results.append(res)
    claims_md, rows = claims_markdown(params)
    source = args.params or "bundled defaults (the paper's identified values)"
    report = outdir / "report.md"
    write_report(report, assemble(params, results, claims_md, source))
    n_match = sum(r["status"] == "match" for r in rows)
    print(f"{n_match} of {len(rows)} stated numbers reproduced")
    print(f"report: {report}")
    for text in _calibration_doubts(outdir, params):
        warn(args, text)
    write_json(
        args.json,
        {
            "report": str(report),
            "stages": {r.title: {"seconds": r.seconds} for r in results},
            "claims": rows,
        },
    )
    sys.stdout.flush()
    return 0
