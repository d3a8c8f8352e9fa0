"""``cabledamp identify``: cable and drive parameters from measured records (Secs. 2.1.2-2.1.3).

k_L, b_L by the least squares of Eqs. (14)-(18), then I_i, b_Mi, k_ti by Eqs. (19)-(23), from one or
more records in the record format (a sweep on one drive with preload on the other, and the swapped
experiment). The parameter file supplies the geometry and the beam (m, k, b) as known. Each
identified model is simulated against every record (Figs. 6-11): NRMSE in the JSON, PNG plots with
``--report DIR``.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
from collections.abc import Callable, Iterator

from cabledamp.commands.common import (
    INPUT_FILE,
    OUTPUT_DIR,
    OUTPUT_FILE,
    add_json_option,
    add_params_option,
    add_path_option,
    params_from,
    write_json,
)
from cabledamp.core.errors import InputError
from cabledamp.core.fileio import write_atomic
from cabledamp.core.records import read_record
from cabledamp.derivation.parameters import to_toml
from cabledamp.numerics.record_prep import IDENTIFICATION

DEFAULT_CUTOFF = IDENTIFICATION.cutoff  # Hz

UNITS = {
    "k_L": "N",
    "b_L": "N s",
    "I_1": "kg m^2",
    "I_2": "kg m^2",
    "b_M1": "N m s",
    "b_M2": "N m s",
    "k_t1": "N m/A",
    "k_t2": "N m/A",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_path_option(
        parser,
        "--data",
        INPUT_FILE,
        action="append",
        required=True,
        metavar="D.csv",
        help="a record in the record format (repeatable)",
    )
    add_params_option(parser)
    parser.add_argument(
        "--cutoff",
        type=float,
        default=DEFAULT_CUTOFF,
        help=f"zero-phase low-pass before differentiation, Hz ({DEFAULT_CUTOFF:g})",
    )
    add_path_option(
        parser,
        "--report",
        OUTPUT_DIR,
        metavar="DIR",
        help="write the verification plots (PNG) here",
    )
    add_path_option(
        parser,
        "--save-params",
        OUTPUT_FILE,
        metavar="P.toml",
        help="write the parameter set with the identified values",
    )
    parser.add_argument(
        "--no-verify", action="store_true", help="skip the verification simulations"
    )
    add_json_option(parser)


@contextlib.contextmanager
def _progress() -> Iterator[Callable[[str], None]]:
    """The current step on stderr while it runs, when stderr is a terminal."""
    if not sys.stderr.isatty():
        yield lambda _msg: None
        return
    from rich.console import Console

    with Console(stderr=True).status("identify") as status:
        yield lambda msg: status.update(f"identify: {msg}")


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.5g}"


def run(args: argparse.Namespace) -> int:
    """Identify, verify, print a table; --json, --report, --save-params write the results."""
    from cabledamp.identification.cable_drive import identified_params, identify, verify

    if args.no_verify and args.report:
        raise InputError(
            "--report", None, "the report holds the verification plots; drop --no-verify"
        )
    params = params_from(args)
    if not (math.isfinite(args.cutoff) and args.cutoff > 0):
        raise InputError("identify", "cutoff", "must be a positive frequency in Hz")
    records = [read_record(path) for path in args.data]
    with _progress() as step:
        step(f"Eqs. (14)-(23) on {len(records)} record(s)")
        result = identify(records, params, cutoff=args.cutoff)
        if not args.no_verify:
            step(f"simulating the identified model against {len(records)} record(s)")
        verification = {} if args.no_verify else verify(params, result, records)

    print(f"{'parameter':<10} {'identified':>12} {'std error':>11} {'rel':>8}  unit     file value")
    for n in result.parameters:  # in the order of cable_drive.IDENTIFIED
        v, e = result.parameters[n], result.std_errors[n]
        rel = "-" if e is None or v == 0 else f"{100 * e / abs(v):.2f} %"
        flag = "  (not identified)" if n in result.not_identified else ""
        print(f"{n:<10} {v:>12.5g} {_fmt(e):>11} {rel:>8}  {UNITS[n]:<8} {params[n]:.5g}{flag}")
    print(
        "condition numbers: "
        + ", ".join(
            f"{k} {p.condition_number:.3g} (scaled {p.condition_number_scaled:.3g})"
            for k, p in result.problems.items()
        )
    )
    for key, check in verification.items():
        print(f"NRMSE {key}: " + ", ".join(f"{n} {v:.3g}" for n, v in check.nrmse.items()))
    for note in result.notes:
        print(f"note: {note}")

    paths = []
    if args.report and verification:
        from cabledamp.reports.identification import write_plots

        paths = [str(p) for p in write_plots(args.report, verification)]
        print(f"plots: {', '.join(paths)}")
    if args.save_params:
        new = identified_params(params, result)
        write_atomic(
            args.save_params,
            to_toml(new, header=f"identified by cabledamp identify from {', '.join(args.data)}"),
        )
    summary = {
        "parameters": result.parameters,
        "std_errors": result.std_errors,
        "condition_numbers": result.condition_numbers,
        "condition_numbers_scaled": {
            k: p.condition_number_scaled for k, p in result.problems.items()
        },
        "nrmse": {k: c.nrmse for k, c in verification.items()},
        "problems": {k: p.as_dict() for k, p in result.problems.items()},
        "printed_eq21": result.printed_eq21,
        "notes": result.notes,
        "not_identified": result.not_identified,
        "excitation_db": result.excitation,
        "records": list(args.data),
        "cutoff_hz": args.cutoff,
        "known_from_params": {
            n: params[n]
            for n in ("m", "k", "b", "r", "r_1", "r_2", "y_n", "y_1", "y_2", "dx_1", "dx_2")
        },
        "plots": paths,
    }
    write_json(args.json, summary)  # non-finite numbers as null
    return 0
