"""``cabledamp commission``: a new stand from its records to a checked controller folder.

Identify (Secs. 2.1.2-2.1.3), diagnose every record, merge the effects into OUT/parameters.toml,
design the embedded controller for the corrected model (Sec. 4), margins and a box from the
identification's uncertainty, generate OUT/generated/, predict |x_n/w| in closed loop against
the beam alone, and write OUT/report.md (see `cabledamp.reports.commission`).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from cabledamp.codegen.sources import PRECISIONS
from cabledamp.commands.common import (
    INPUT_FILE,
    OUTPUT_DIR,
    add_json_option,
    add_params_option,
    add_path_option,
    params_from,
    spinner,
    write_json,
)
from cabledamp.core.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    add_path_option(
        parser,
        "--data",
        INPUT_FILE,
        action="append",
        required=True,
        metavar="D.csv",
        help="a record in the record format: drive sweeps (repeatable)",
    )
    add_path_option(parser, "--out", OUTPUT_DIR, required=True, metavar="OUT", help="output folder")
    parser.add_argument(
        "--precision", choices=PRECISIONS, default="double", help="of the generated controller"
    )
    parser.add_argument(
        "--amplitude",
        type=float,
        default=2.0,
        metavar="N",
        help="sine tip force of the prediction, N",
    )
    parser.add_argument(
        "--no-sil",
        action="store_true",
        help="leave out the software-in-the-loop run (plant and controller FMUs with FMPy)",
    )
    parser.add_argument(
        "--no-pil",
        action="store_true",
        help="leave out the processor-in-the-loop run (the harness on QEMU)",
    )
    parser.add_argument(
        "--target",
        choices=("cortex-m7", "cortex-m4"),
        default=None,
        help="the PIL target (default: cortex-m7 for double, cortex-m4 for single)",
    )
    add_json_option(parser)


def run(args: argparse.Namespace) -> int:
    """Commission the stand; print the verdict and the predicted reductions."""
    from cabledamp.core.fileio import to_plain
    from cabledamp.core.records import read_record
    from cabledamp.reports.commission import Settings, commission
    from cabledamp.reports.commission_report import result_json, write_report

    if not (math.isfinite(args.amplitude) and args.amplitude > 0):
        raise InputError("--amplitude", None, "must be a positive force in N")
    params = params_from(args)
    for path in args.data:  # every record is read (and checked) before anything is written
        read_record(path)
    settings = Settings(
        precision=args.precision,
        amplitude_n=args.amplitude,
        sil=not args.no_sil,
        pil=not args.no_pil,
        target=args.target,
    )
    update, stop = spinner("commission")
    try:
        result = commission(list(args.data), params, Path(args.out), settings, update)
        report = write_report(result, Path(args.out))
    finally:
        stop()
    p = result.prediction
    print(f"effects: {', '.join(result.merged.effects) or 'none'}")
    print(
        "reduction [dB] at "
        + ", ".join(f"{f:.3g} Hz {r:.1f}" for f, r in zip(p.f_hz, p.reduction_db, strict=True))
        + f" ({p.amplitude_n:g} N)"
    )
    for reason in result.reasons:
        print(reason)
    if result.sil is not None:
        s = result.sil
        print(
            "SIL [dB] at "
            + ", ".join(f"{f:.3g} Hz {r:.1f}" for f, r in zip(s.f_hz, s.reduction_db, strict=True))
            + f" (largest difference to the prediction {s.largest_difference_db:.2f} dB)"
        )
    if result.pil is not None:
        pil = result.pil
        worst = max(pil.max_abs.get("i1", 0.0), pil.max_abs.get("i2", 0.0))
        word = "passed" if pil.passed else "FAILED"
        print(f"PIL on {pil.target} (QEMU): {word}, currents within {worst:.3g} A of x86")
    else:
        print(f"PIL: {result.pil_reason}")
    print(f"verdict: {result.verdict}")
    print(f"wrote {Path(args.out) / 'parameters.toml'}, {result.generated['folder']}, {report}")
    write_json(args.json, to_plain(result_json(result)))
    return 0
