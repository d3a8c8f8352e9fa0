"""``cabledamp identify-beam``: beam parameters from a free-decay record (Sec. 2.1.1)."""

from __future__ import annotations

import argparse

from cabledamp.commands.common import (
    INPUT_FILE,
    OUTPUT_FILE,
    add_json_option,
    add_params_option,
    add_path_option,
    params_from,
    write_json,
)
from cabledamp.core.fileio import write_atomic
from cabledamp.core.records import DECAY_COLUMNS, read_record
from cabledamp.derivation.parameters import to_toml


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_path_option(
        parser,
        "--data",
        INPUT_FILE,
        required=True,
        metavar="decay.csv",
        help="free-decay record with columns t [s] and a (accelerometer, any unit)",
    )
    parser.add_argument("--E", type=float, required=True, help="Young's modulus, Pa")
    parser.add_argument("--J", type=float, required=True, help="second moment of area, m^4")
    parser.add_argument("--L", type=float, required=True, help="beam length, m")
    add_path_option(
        parser,
        "--save-params",
        OUTPUT_FILE,
        metavar="OUT.toml",
        help="write --params (or the bundled set) with the identified m, k, b",
    )
    add_params_option(parser)
    add_json_option(parser)


def run(args: argparse.Namespace) -> int:
    """Fit the decay, print Eqs. (7)-(13), write --json / --save-params."""
    from cabledamp.identification.beam import identify_beam

    record = read_record(args.data, required=DECAY_COLUMNS)
    result = identify_beam(record, args.E, args.J, args.L)
    out = result.as_dict()
    rows = [
        ("Eq. (7)", "f_d", out["f_d_hz"], "Hz"),
        ("Eq. (8)", "log decrement / period", out["log_decrement"], ""),
        ("Eq. (9)", "zeta", out["zeta"], ""),
        ("Eq. (10)", "f", out["f_hz"], "Hz"),
        ("Eq. (11)", "k", out["k"], "N/m"),
        ("Eq. (13)", "m", out["m"], "kg"),
        ("Eq. (13)", "b", out["b"], "N s/m"),
    ]
    for where, name, value, unit in rows:
        print(f"{where:<9} {name:<24} {value:>12.6g} {unit}")
    fit = result.fit
    print(
        f"fit from t = {fit.t_start:.3g} s over {fit.t_span:.3g} s: offset {fit.offset:.4g}, "
        f"amplitude {fit.amplitude:.4g}, residual NRMSE {fit.nrmse:.3g}"
    )
    if args.save_params:
        params = params_from(args)
        params.update(m=result.m, k=result.k, b=result.b)
        write_atomic(args.save_params, to_toml(params, header=f"beam identified from {args.data}"))
    write_json(args.json, out)
    return 0
