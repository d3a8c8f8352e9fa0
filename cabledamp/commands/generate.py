"""``cabledamp generate [--params P] [--out DIR] [--check]``: the generated C folder.

Writes CasADi C for plant and controller, the embedding API, the closed-loop harness, the C unit
tests and the build files into DIR (default ``generated/`` below the current directory).  A
no-op when DIR's MANIFEST already records the same content hash.

``--check`` writes nothing: it compares DIR with what its own parameter file
(DIR/parameters.toml, written by every generation) gives, or with --params/--set when given,
and exits 1, listing the files and the exact command that reproduces DIR, when any byte
differs.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from cabledamp.commands.common import (
    OUTPUT_DIR,
    add_json_option,
    add_params_option,
    add_path_option,
    params_from,
    write_json,
)

DEFAULT_SUBSTEPS = 2  # as cabledamp.codegen.generate.Options (imported when the command runs)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    add_path_option(
        parser, "--out", OUTPUT_DIR, metavar="DIR", default="generated", help="output folder"
    )
    parser.add_argument(
        "--check",
        action="store_true",
        help="regenerate without writing; exit 1 listing every file of DIR that differs",
    )
    parser.add_argument(
        "--force", action="store_true", help="rewrite every file even when DIR is up to date"
    )
    parser.add_argument(
        "--substeps",
        type=int,
        default=None,
        metavar="N",
        help="RK4 sub-steps per plant step (default: 2; with --check, the folder's own)",
    )
    add_json_option(parser)


def _command(params_file: str | None, out: Path, substeps: int) -> str:
    parts = ["cabledamp generate"]
    if params_file:
        parts.append(f"--params {shlex.quote(str(params_file))}")
    if substeps != DEFAULT_SUBSTEPS:
        parts.append(f"--substeps {substeps}")
    parts.append(f"--out {shlex.quote(str(out))}")
    return " ".join(parts)


def run(args: argparse.Namespace) -> int:
    """Generate (or check) the folder; --json writes the file list and the content hash."""
    from cabledamp.codegen.generate import check, generate
    from cabledamp.codegen.manifest import folder_inputs
    from cabledamp.codegen.sources import Options
    from cabledamp.core.errors import InputError

    if args.substeps is not None and args.substeps < 1:
        raise InputError("--substeps", "substeps", "must be a positive integer")
    out = Path(args.out)
    if args.check:
        return _check(args, out, check, folder_inputs, Options)
    params = params_from(args)
    options = Options(substeps=args.substeps or DEFAULT_SUBSTEPS)
    result = generate(params, out, options, force=args.force)
    write_json(args.json, result.as_dict())
    state = "written" if result.written else "already up to date"
    print(f"{out}: {len(result.files)} files {state} (content hash {result.content_hash})")
    return 0


def _check(
    args: argparse.Namespace, out: Path, check: Any, folder_inputs: Any, options: Any
) -> int:
    """--check: compare the folder with what its own parameter file (or --params) gives."""
    from cabledamp.derivation.parameters import load_params

    own, own_substeps = folder_inputs(out)
    substeps = args.substeps or own_substeps or DEFAULT_SUBSTEPS
    chosen = bool(args.params or args.set)
    if chosen or own is None:
        params = params_from(args)
        params_file = args.params
    else:
        params = load_params(own)
        params_file = str(own)
    result = check(params, out, options(substeps=substeps))
    payload = result.as_dict()
    payload["parameters_file"] = params_file or "bundled defaults"
    payload["substeps"] = substeps
    if not result.differing:
        write_json(args.json, payload)
        what = f"its own {own}" if params_file == str(own) and own else params_file or "defaults"
        print(
            f"{out}: up to date with {what} ({len(result.files)} files, "
            f"content hash {result.content_hash})"
        )
        return 0
    print(
        f"{out}: {len(result.differing)} file(s) differ from what cabledamp generates from "
        f"{params_file or 'the bundled defaults'}:"
    )
    for name in result.differing:
        print(f"  {name}")
    advice = []
    if own is not None and chosen:
        differs_from_own = load_params(own) != params
        if differs_from_own:
            advice.append(
                f"{out} was generated from another parameter set ({own}); to regenerate it "
                f"from yours (replacing that set): {_command(args.params, out, substeps)}"
            )
    if own is not None:
        advice.append(
            f"to bring {out} up to date with its own parameter set: "
            f"{_command(str(own), out, own_substeps or substeps)}"
        )
    else:
        advice.append(f"regenerate with: {_command(params_file, out, substeps)}")
    payload["reproduce"] = advice[-1].split(": ", 1)[1]
    write_json(args.json, payload)
    for line in advice:
        print(line, file=sys.stderr)
    return 1
