"""``cabledamp generate [--params P] [--out DIR] [--precision double|single] [--check
[--regenerate]]``: the generated C folder.

Writes CasADi C for plant and controller, the embedding API, the closed-loop harness, the C unit
tests and the build files into DIR (default ``generated/`` below the current directory).  A
no-op when DIR's MANIFEST records the input hash of these inputs and every file its sha256.
``--precision single``: the controller computes in ``float`` throughout (the folder's README and
MANIFEST say so; the precision is part of the input hash), the plant model stays double.

``--check`` writes and derives nothing: it recomputes the input hash (the parameter set - DIR's
own parameters.toml, or --params/--set when given -, the options, the templates, the generator's
sources, the tool versions) and every file's sha256 and compares them with DIR/MANIFEST; exit 0
when they agree, 1 (listing the files and the command that reproduces DIR) when not.
``--check --regenerate`` also generates the folder afresh into a temporary folder and compares
it with DIR as skeleton and numbers: equal text apart from the floating-point literals, and
every number within a relative 1e-9 (with a floor of 1e-12 times the largest magnitude on its
line, for rounding residue of exact zeros); exit 1 when a file is not equivalent.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from cabledamp.codegen.sources import PRECISIONS, Options, check_prefix
from cabledamp.commands.common import (
    OUTPUT_DIR,
    add_json_option,
    add_params_option,
    add_path_option,
    params_from,
    write_json,
)

DEFAULT_SUBSTEPS = Options.substeps
DEFAULT_PRECISION = Options.precision
DEFAULT_PREFIX = Options.prefix


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    add_path_option(
        parser, "--out", OUTPUT_DIR, metavar="DIR", default="generated", help="output folder"
    )
    parser.add_argument(
        "--check",
        action="store_true",
        help="compare DIR with its MANIFEST (input hash, file hashes) without deriving; "
        "exit 1 listing every file that differs",
    )
    parser.add_argument(
        "--regenerate",
        action="store_true",
        help="with --check: also generate afresh into a temporary folder and compare with DIR "
        "as skeleton and numbers (rtol 1e-9)",
    )
    parser.add_argument(
        "--force", action="store_true", help="rewrite every file even when DIR is up to date"
    )
    parser.add_argument(
        "--substeps",
        type=int,
        default=None,
        metavar="N",
        help=f"RK4 sub-steps per plant step (default: {DEFAULT_SUBSTEPS}; with --check, the "
        "folder's own)",
    )
    parser.add_argument(
        "--precision",
        choices=PRECISIONS,
        default=None,
        help="of the controller: double (default) or single (float throughout, for an FPU "
        "without double such as the Cortex-M4F's); with --check, the folder's own",
    )
    parser.add_argument(
        "--prefix",
        default=None,
        metavar="NAME",
        help=f"of every external C symbol (NAME_...) and macro (NAME_ in upper case), so that "
        f"two folders link into one program (default: {DEFAULT_PREFIX}; with --check, the "
        "folder's own)",
    )
    add_json_option(parser)


def _command(
    params_file: str | None,
    out: Path,
    substeps: int,
    precision: str = DEFAULT_PRECISION,
    prefix: str = DEFAULT_PREFIX,
) -> str:
    parts = ["cabledamp generate"]
    if params_file:
        parts.append(f"--params {shlex.quote(str(params_file))}")
    if substeps != DEFAULT_SUBSTEPS:
        parts.append(f"--substeps {substeps}")
    if precision != DEFAULT_PRECISION:
        parts.append(f"--precision {precision}")
    if prefix != DEFAULT_PREFIX:
        parts.append(f"--prefix {prefix}")
    parts.append(f"--out {shlex.quote(str(out))}")
    return " ".join(parts)


def run(args: argparse.Namespace) -> int:
    """Generate (or check) the folder; --json writes the file list and the content hash."""
    from cabledamp.core.errors import InputError

    if args.substeps is not None and args.substeps < 1:
        raise InputError("--substeps", "substeps", "must be a positive integer")
    if args.regenerate and not args.check:
        raise InputError("--regenerate", None, "only goes with --check")
    out = Path(args.out)
    if args.check:
        return _check(args, out)
    from cabledamp.codegen.generate import generate

    params = params_from(args)
    options = Options(
        substeps=args.substeps or DEFAULT_SUBSTEPS,
        precision=args.precision or DEFAULT_PRECISION,
        prefix=check_prefix(DEFAULT_PREFIX if args.prefix is None else args.prefix),
    )
    result = generate(params, out, options, force=args.force)
    write_json(args.json, result.as_dict())
    state = "written" if result.written else "already up to date"
    print(f"{out}: {len(result.files)} files {state} (content hash {result.content_hash})")
    return 0


def _check(args: argparse.Namespace, out: Path) -> int:
    """--check: compare the folder with its MANIFEST for its own parameter file (or --params)."""
    from cabledamp.codegen.manifest import (
        check_folder,
        folder_inputs,
        folder_precision,
        folder_prefix,
        parameters_text,
    )

    own, own_substeps = folder_inputs(out)
    substeps = args.substeps or own_substeps or DEFAULT_SUBSTEPS
    precision = args.precision or folder_precision(out) or DEFAULT_PRECISION
    prefix = args.prefix if args.prefix is not None else folder_prefix(out) or DEFAULT_PREFIX
    check_prefix(prefix)
    options = Options(substeps=substeps, precision=precision, prefix=prefix)
    args.precision = precision
    args.prefix = prefix
    chosen = bool(args.params or args.set)
    params: Any = None
    if chosen or own is None:
        params = params_from(args)
        params_file = args.params
    else:
        params_file = str(own)
    if args.regenerate:
        from cabledamp.codegen.generate import check
        from cabledamp.derivation.parameters import load_params

        result = check(params or load_params(own), out, options, regenerate=True)
    else:
        text = parameters_text(params) if params is not None else None
        result = check_folder(out, options, text)
    payload = result.as_dict()
    payload["parameters_file"] = params_file or "bundled defaults"
    payload["substeps"] = substeps
    payload["precision"] = precision
    payload["prefix"] = prefix
    if result.comparison is not None:
        print(result.comparison.report())
    if not result.differing:
        write_json(args.json, payload)
        what = f"its own {own}" if params_file == str(own) and own else params_file or "defaults"
        print(
            f"{out}: up to date with {what} ({len(result.files)} files, "
            f"content hash {result.content_hash})"
        )
        return 0
    _report_stale(args, out, result, params_file, own, own_substeps, substeps, payload)
    return 1


def _report_stale(
    args: argparse.Namespace,
    out: Path,
    result: Any,
    params_file: str | None,
    own: Path | None,
    own_substeps: int | None,
    substeps: int,
    payload: dict[str, Any],
) -> None:
    """What differs, and the commands that bring the folder up to date."""
    print(
        f"{out}: {len(result.differing)} file(s) differ from what cabledamp generates from "
        f"{params_file or 'the bundled defaults'}:"
    )
    deep = result.comparison.differing if result.comparison is not None else []
    for name in result.differing:
        why = []
        if name in result.changed:
            why.append("missing" if not (out / name).is_file() else "not the recorded bytes")
        if name == "MANIFEST" and result.inputs_differ:
            why.append("recorded for other inputs: " + ", ".join(result.inputs_differ))
        if name in deep:
            why.append("not equivalent to a fresh generation")
        print(f"  {name} ({'; '.join(why)})" if why else f"  {name}")
    advice = []
    if own is not None and (args.params or args.set):
        from cabledamp.derivation.parameters import load_params

        if load_params(own) != params_from(args):
            advice.append(
                f"{out} was generated from another parameter set ({own}); to regenerate it "
                f"from yours (replacing that set): "
                f"{_command(args.params, out, substeps, args.precision, args.prefix)}"
            )
    if own is not None:
        advice.append(
            f"to bring {out} up to date with its own parameter set: "
            f"{_command(str(own), out, own_substeps or substeps, args.precision, args.prefix)}"
        )
    else:
        advice.append(
            f"regenerate with: {_command(params_file, out, substeps, args.precision, args.prefix)}"
        )
    payload["reproduce"] = advice[-1].split(": ", 1)[1]
    write_json(args.json, payload)
    for line in advice:
        print(line, file=sys.stderr)
