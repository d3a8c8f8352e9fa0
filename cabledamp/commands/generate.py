"""``cabledamp generate [--params P] [--out DIR] [--check]``: the generated C folder.

Writes CasADi C for plant and controller, the embedding API, the closed-loop harness, the C unit
tests and the build files into DIR (default ``generated/`` below the current directory).  A
no-op when DIR's MANIFEST already records the same content hash.  ``--check`` regenerates
without writing and exits 1, listing the files, when any byte of DIR differs.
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
    write_json,
)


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
        "--substeps", type=int, default=2, metavar="N", help="RK4 sub-steps per plant step"
    )
    add_json_option(parser)


def run(args: argparse.Namespace) -> int:
    """Generate (or check) the folder; --json writes the file list and the content hash."""
    from cabledamp.codegen.generate import Options, check, generate
    from cabledamp.core.errors import InputError

    if args.substeps < 1:
        raise InputError("--substeps", "substeps", "must be a positive integer")
    params = params_from(args)
    out = Path(args.out)
    options = Options(substeps=args.substeps)
    if args.check:
        result = check(params, out, options)
        write_json(args.json, result.as_dict())
        if result.differing:
            print(f"{out}: {len(result.differing)} file(s) differ from what cabledamp generates:")
            for name in result.differing:
                print(f"  {name}")
            print(f"regenerate with: cabledamp generate --out {out}", file=sys.stderr)
            return 1
        print(f"{out}: up to date ({len(result.files)} files, content hash {result.content_hash})")
        return 0
    result = generate(params, out, options, force=args.force)
    write_json(args.json, result.as_dict())
    state = "written" if result.written else "already up to date"
    print(f"{out}: {len(result.files)} files {state} (content hash {result.content_hash})")
    return 0
