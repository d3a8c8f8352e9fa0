"""``cabledamp diagnose --controller DIR``: a closed-loop record against the model in closed loop.

The record is the Sec. 4 test: the controller of the generated folder DIR running, a shaker
force at the tip.  The model (the parameter file's, default DIR's own) runs in closed loop with
that controller from the measured force and is compared on every sensor channel in its noise
units (`cabledamp.diagnosis.loop_workflow`).  Printed: the rounds of candidates, the missing
effects, the held-out gap and score, |x_n/w| of record and models; with ``--out-params`` the
extended parameter file and the damping a controller re-designed for it is predicted to reach.
"""

from __future__ import annotations

import argparse
import time

from cabledamp.commands.common import params_from, spinner, warn
from cabledamp.core.records import read_record


def run_closed_loop(args: argparse.Namespace) -> int:
    """Diagnose a closed-loop record; print and write the results."""
    from cabledamp.diagnosis.loop_damping import with_damping
    from cabledamp.diagnosis.loop_workflow import diagnose_closed_loop
    from cabledamp.reports.controller_folder import load_controller_folder
    from cabledamp.reports.diagnose_outputs import (
        Outputs,
        closed_loop_lines,
        header,
        write_outputs,
    )
    from cabledamp.reports.loop_diagnosis import write_loop_report

    folder = load_controller_folder(args.controller)
    for note in folder.notes:
        warn(args, note)
    given = getattr(args, "params", None) or getattr(args, "set", None)
    params = params_from(args) if given else dict(folder.params)
    record = read_record(args.data)
    update, stop = spinner("diagnose")
    t0 = time.perf_counter()
    try:
        diag = diagnose_closed_loop(
            record.columns,
            params,
            folder.ctrl,
            source=str(args.data),
            progress=update,
            n_blocks=args.blocks,
        )
        if args.out_params:
            update("re-designing the controller for the corrected model")
        diag = with_damping(diag, redesign=bool(args.out_params))
    finally:
        stop()
    seconds = time.perf_counter() - t0
    print("\n".join(closed_loop_lines(diag, folder.path)))
    print(f"({seconds:.1f} s)")
    head = header(diag, args.data, args.controller)
    lines = write_outputs(
        diag,
        Outputs(args.json, args.out_params, args.report, args.generate),
        head,
        lambda out: write_loop_report(diag, list(diag.damping), out),
        {"seconds": seconds},
    )
    for line in lines:
        print(line)
    return 0
