"""``cabledamp diagnose --data D.csv``: which effect the model lacks, the model with it.

Steps (see `cabledamp.diagnosis.workflow`): baseline on training blocks and its held-out gap;
where the residual sits (time, frequency, operating condition, equation, channel); every named
effect refit with the nominal parameters and ranked; the best named when it beats what noise
explains.
``--report DIR`` writes report.md with PNGs, ``--out-params FILE`` the extended parameter file,
``--generate DIR`` the generated code of the extended model (as ``cabledamp generate``).
"""

from __future__ import annotations

import argparse
import time

from cabledamp.commands.common import (
    add_json_option,
    add_params_option,
    declare_paths,
    params_from,
    spinner,
)
from cabledamp.core.errors import InputError
from cabledamp.core.records import read_record


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    parser.add_argument("--data", required=True, metavar="D.csv", help="the measured record")
    add_params_option(parser)
    add_json_option(parser)
    parser.add_argument("--report", metavar="DIR", help="write report.md and PNGs into DIR")
    parser.add_argument(
        "--out-params", metavar="FILE", help="write the extended parameter file (TOML)"
    )
    parser.add_argument(
        "--generate", metavar="DIR", help="generate the code of the extended model into DIR"
    )
    parser.add_argument(
        "--blocks", type=int, default=8, metavar="N", help="contiguous blocks, alternately held out"
    )
    parser.add_argument(
        "--controller",
        metavar="DIR",
        help="the generated folder whose controller ran (a closed-loop shaker record, Sec. 4): "
        "the model is run in closed loop with it; --params defaults to DIR's parameter set",
    )
    declare_paths(parser, inputs=["data"], files=["out_params"], dirs=["report", "generate"])


def run(args: argparse.Namespace) -> int:
    """Diagnose the record; print the ranking and the result."""
    if args.blocks < 4 or args.blocks % 2:
        raise InputError("--blocks", "blocks", "must be an even number >= 4")
    if args.controller:
        from cabledamp.commands.diagnose_loop import run_closed_loop

        return run_closed_loop(args)
    from cabledamp.diagnosis.workflow import diagnose
    from cabledamp.reports.diagnose_outputs import Outputs, header, open_loop_lines, write_outputs
    from cabledamp.reports.diagnosis import write_report

    params = params_from(args)
    record = read_record(args.data)
    update, stop = spinner("diagnose")
    t0 = time.perf_counter()
    try:
        diag = diagnose(
            record.columns, params, source=str(args.data), progress=update, n_blocks=args.blocks
        )
    finally:
        stop()
    seconds = time.perf_counter() - t0
    print("\n".join(open_loop_lines(diag)))
    print(f"({seconds:.1f} s)")
    head = header(diag, args.data)
    files = Outputs(args.json, args.out_params, args.report, args.generate)
    lines = write_outputs(
        diag, files, head, lambda out: write_report(diag, out), {"seconds": seconds}
    )
    for line in lines:
        print(line)
    return 0
