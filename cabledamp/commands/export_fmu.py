"""``cabledamp export-fmu``: an FMI 2.0 FMU (Model Exchange and Co-Simulation).

Of the plant (inputs i1, i2, x, xd, w; outputs x_n, phi1, phi2, F_1, F_2), or with
``--closed-loop`` of plant and embedded discrete controller (inputs x, xd, w; outputs x_n,
phi1, phi2, i1, i2, F_1, F_2), or with ``--controller`` of the embedded controller alone
(Co-Simulation; inputs x_n, phi1, phi2, x; outputs i1, i2, fault_flag, fault_count).  The FMU
carries its sources and a Linux x86-64 binary.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cabledamp.codegen.fmu import (
    CLOSED_LOOP_ID,
    CONTROLLER_ID,
    DEFAULT_CS_MAX_STEP,
    PLANT_ID,
    FmuBuildError,
    export_fmu,
)
from cabledamp.codegen.sources import check_prefix
from cabledamp.commands.common import (
    OUTPUT_FILE,
    add_json_option,
    add_params_option,
    add_path_option,
    params_from,
    write_json,
)
from cabledamp.core.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    parser.add_argument(
        "--closed-loop",
        action="store_true",
        help="plant and the embedded discrete controller together (inputs x, xd, w)",
    )
    parser.add_argument(
        "--controller",
        action="store_true",
        help="the embedded controller alone, Co-Simulation, one sample per Ts "
        "(inputs x_n, phi1, phi2, x; outputs i1, i2, fault_flag, fault_count); "
        "not with --closed-loop",
    )
    parser.add_argument(
        "--prefix",
        default=None,
        metavar="NAME",
        help="with --controller: the prefix of the generated C inside (as generate --prefix; "
        "default cabledamp), and the model identifier NAME_embedded_controller",
    )
    add_path_option(
        parser,
        "--out",
        OUTPUT_FILE,
        metavar="FILE.fmu",
        help=f"output file (default: {PLANT_ID}.fmu, {CLOSED_LOOP_ID}.fmu or "
        f"{CONTROLLER_ID}.fmu here)",
    )
    parser.add_argument(
        "--cs-max-step",
        type=float,
        default=DEFAULT_CS_MAX_STEP,
        metavar="H",
        help=f"start value of the FMU's cs_max_step [s] (default {DEFAULT_CS_MAX_STEP:g})",
    )
    add_json_option(parser)


def run(args: argparse.Namespace) -> int:
    """Write the FMU; --json writes its GUID, files, variables and notes."""
    if args.controller and args.closed_loop:
        raise InputError(
            "<command line>",
            "--controller",
            "is the controller alone and --closed-loop plant and controller: give one of them",
        )
    if args.prefix is not None and not args.controller:
        raise InputError("<command line>", "--prefix", "goes with --controller only")
    prefix = check_prefix("cabledamp" if args.prefix is None else args.prefix)
    params = params_from(args)
    ident = CONTROLLER_ID if args.controller else CLOSED_LOOP_ID if args.closed_loop else PLANT_ID
    if args.controller:
        ident = prefix + ident[len("cabledamp") :]
    default = f"{ident}.fmu"
    out = Path(args.out or default)
    if out.suffix.lower() != ".fmu":
        raise InputError(str(out), "--out", "the output file name must end in .fmu")
    if out.exists() and out.is_dir():
        raise InputError(str(out), "--out", "is a directory; give a file name ending in .fmu")
    if not (args.cs_max_step > 0.0 and args.cs_max_step < float("inf")):
        raise InputError("<command line>", "--cs-max-step", "must be a positive number of s")
    try:
        result = export_fmu(
            params,
            out,
            closed_loop=args.closed_loop,
            cs_max_step=args.cs_max_step,
            controller=args.controller,
            prefix=prefix,
        )
    except FmuBuildError as exc:
        print(f"cabledamp export-fmu: {exc}", file=sys.stderr)
        return 1
    if result.controller:
        print(f"wrote {result.path} (controller, FMI 2.0 CS, one sample per communication Ts)")
    else:
        kind = "closed loop (plant + controller)" if result.closed_loop else "plant"
        print(f"wrote {result.path} ({kind}, FMI 2.0 ME + CS, {result.n_states} states)")
    print(f"  GUID {result.guid}")
    if result.ts is not None:
        print(f"  controller sample time {result.ts:g} s")
    for note in result.notes:
        print(f"  note: {note}")
    write_json(
        args.json,
        {
            "fmu": str(result.path),
            "guid": result.guid,
            "model_identifier": result.model_identifier,
            "closed_loop": result.closed_loop,
            "controller": result.controller,
            "fmi_version": "2.0",
            "fmi_types": list(result.fmi_types),
            "n_states": result.n_states,
            "Ts": result.ts,
            "files": list(result.files),
            "variables": list(result.variables),
            "sha256_sources": result.sha256_sources,
            "notes": list(result.notes),
        },
    )
    return 0
