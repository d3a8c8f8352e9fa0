"""``cabledamp calibrate-geometry``: a cable geometry from stated eigenfrequencies.

Targets: the paper's Sec. 3 values by default, or ``--targets FILE.toml`` with

    [position_mode]
    modes = [{f_hz = 21.27, zeta = 0.4}]
    [torque_mode]
    modes = [{f_hz = 6.87, zeta = 0.2}, {f_hz = 15.78, zeta = 0.5}, {f_hz = 24.95, zeta = 0.6}]

or ``--position F:ZETA`` / ``--torque F:ZETA`` (repeatable).  r, r_1, r_2, y_n and every
non-geometry value are kept from ``--params``; ``--out`` writes the complete parameter file.
A residual beyond the stated precision (--f-tol, --zeta-tol) writes nothing and exits 1
unless ``--allow-residual``; an implausible fitted geometry (a pulley below the cart) is warned
about.
"""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path

from cabledamp.commands.common import (
    INPUT_FILE,
    OUTPUT_FILE,
    add_json_option,
    add_params_option,
    add_path_option,
    params_from,
    warn,
    write_json,
)
from cabledamp.core.errors import InputError
from cabledamp.core.fileio import write_atomic
from cabledamp.derivation.parameters import to_toml, validate
from cabledamp.identification.calibration import F_TOL, PAPER_TARGETS, ZETA_TOL, calibrate


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    add_json_option(parser)
    add_path_option(
        parser,
        "--targets",
        INPUT_FILE,
        metavar="FILE.toml",
        help="target modes, a TOML file: [position_mode] modes = [{f_hz = 21.27, zeta = 0.4}] "
        "and [torque_mode] modes = [...] (format above)",
    )
    parser.add_argument(
        "--position",
        action="append",
        metavar="F:ZETA",
        default=[],
        help="a position-mode target (Hz:damping ratio)",
    )
    parser.add_argument(
        "--torque",
        action="append",
        metavar="F:ZETA",
        default=[],
        help="a torque-mode target (repeatable)",
    )
    parser.add_argument("--f-tol", type=float, default=F_TOL, help="frequency precision [Hz]")
    parser.add_argument("--zeta-tol", type=float, default=ZETA_TOL, help="damping precision")
    parser.add_argument(
        "--allow-residual",
        action="store_true",
        help="write --out and exit 0 even when a residual exceeds the stated precision",
    )
    add_path_option(
        parser,
        "--out",
        OUTPUT_FILE,
        metavar="P.toml",
        help="write the complete calibrated parameters",
    )


def geometry_doubts(geometry: dict[str, float], params: dict[str, float]) -> list[str]:
    """Fitted pulley positions a real stand is unlikely to have (Eq. (4)'s geometry)."""
    out = []
    for i in (1, 2):
        y, dx = geometry.get(f"y_{i}", params[f"y_{i}"]), geometry.get(f"dx_{i}", params[f"dx_{i}"])
        if y < 0.0:
            out.append(
                f"the fitted drive-{i} pulley sits below the cart (y_{i} = {y:.3g} m < 0); "
                "check the targets and the non-geometry parameters (k_L, r_i)"
            )
        if dx > 10.0 * params["y_n"]:
            out.append(
                f"the fitted drive-{i} pulley is {dx:.3g} m from the beam (dx_{i} > 10 y_n); "
                "check the targets and the non-geometry parameters"
            )
    return out


def _pair(text: str, option: str) -> tuple[float, float]:
    try:
        f, z = (float(v) for v in text.split(":"))
    except ValueError:
        raise InputError(option, None, f"'{text}' is not F:ZETA (e.g. 21.27:0.4)")
    return f, z


def read_targets(path: str) -> dict[str, list[tuple[float, float]]]:
    """Targets from a TOML file ({configuration: {modes: [{f_hz, zeta}, ...]}})."""
    try:
        table = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(path, None, f"cannot read the file ({exc.strerror}); check the path")
    except tomllib.TOMLDecodeError as exc:
        raise InputError(path, None, f"not valid TOML ({exc}); fix the syntax")
    out: dict[str, list[tuple[float, float]]] = {}
    for name, sec in table.items():
        if not isinstance(sec, dict) or not isinstance(sec.get("modes"), list):
            raise InputError(path, name, "expected a table with modes = [{f_hz, zeta}, ...]")
        try:
            out[name] = [(float(m["f_hz"]), float(m["zeta"])) for m in sec["modes"]]
        except (KeyError, TypeError, ValueError):
            raise InputError(path, name, "every mode needs numeric f_hz and zeta")
    return out


def run(args: argparse.Namespace) -> int:
    """Calibrate, print residuals, write --out / --json."""
    params = params_from(args)
    if args.targets:
        targets = read_targets(args.targets)
        source = args.targets
    elif args.position or args.torque:
        targets = {}
        if args.position:
            targets["position_mode"] = [_pair(t, "--position") for t in args.position]
        if args.torque:
            targets["torque_mode"] = [_pair(t, "--torque") for t in args.torque]
        source = "--position/--torque"
    else:
        targets, source = PAPER_TARGETS, "paper targets (Sec. 3)"
    if not (args.f_tol > 0 and args.zeta_tol > 0):
        raise InputError("--f-tol/--zeta-tol", None, "tolerances must be positive")
    cal = calibrate(params, targets, args.f_tol, args.zeta_tol, source=source)
    print("geometry: " + ", ".join(f"{k} = {v:.6g}" for k, v in cal.geometry.items()))
    print("invariants: " + ", ".join(f"{k} = {v:.6g}" for k, v in cal.invariants.items()))
    print(f"{'configuration':<15} {'f target':>9} {'f':>10} {'df':>10} {'zeta*':>6} {'zeta':>8}")
    for r in cal.residuals:
        print(
            f"{r['configuration']:<15} {r['f_target']:>9.4f} {r['f_hz']:>10.4f} "
            f"{r['df_hz']:>10.2e} {r['zeta_target']:>6.3f} {r['zeta']:>8.4f}"
        )
    print(
        f"largest residual: {cal.max_weighted_residual:.3g} x stated precision "
        f"(f {args.f_tol:g} Hz, zeta {args.zeta_tol:g}); {cal.notes[1]}"
    )
    new = dict(params)
    new.update(cal.geometry)
    for text in geometry_doubts(cal.geometry, params):
        warn(args, text)
    beyond = cal.max_weighted_residual > 1.0
    result = {**cal.as_dict(), "parameters": new, "within_precision": not beyond}
    if beyond and not args.allow_residual:
        write_json(args.json, result)
        warn(
            args,
            f"a residual is {cal.max_weighted_residual:.3g} x the stated precision: the targets "
            "are not reached with this geometry; "
            + ("nothing written to --out; " if args.out else "")
            + "check the targets, or accept with --allow-residual",
        )
        return 1
    if args.out:
        validate(new, args.out)
        header = (
            f"cabledamp parameter set; geometry calibrated to {source} by\n"
            f"cabledamp calibrate-geometry (r, r_1, r_2, y_n kept from the input)"
        )
        write_atomic(args.out, to_toml(new, header))
    write_json(args.json, result)
    return 0
