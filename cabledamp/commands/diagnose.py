"""``cabledamp diagnose --data D.csv``: which effect the model lacks, the model with it.

Steps (see `cabledamp.diagnosis.workflow`): baseline on training blocks and its held-out gap;
where the residual sits (time, frequency, operating condition, equation, channel); every named
effect refit with the nominal parameters and ranked; the best named when it beats what noise
explains.
``--report DIR`` writes report.md with PNGs, ``--out-params FILE`` the extended parameter file,
``--generate DIR`` runs ``cabledamp generate`` on the extended model.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from cabledamp.commands.common import (
    add_json_option,
    add_params_option,
    declare_paths,
    params_from,
    write_json,
)
from cabledamp.core.errors import InputError
from cabledamp.core.fileio import write_atomic
from cabledamp.core.records import read_record
from cabledamp.derivation.parameters import to_toml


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
        "--generate", metavar="DIR", help="run 'cabledamp generate' on the extended model into DIR"
    )
    parser.add_argument(
        "--blocks", type=int, default=8, metavar="N", help="contiguous blocks, alternately held out"
    )
    declare_paths(parser, inputs=["data"], files=["out_params"], dirs=["report", "generate"])


def _progress() -> tuple[Callable[[str], None], Callable[[], None]]:
    """A spinner with the current step on stderr when it is a terminal; silent otherwise."""
    if not sys.stderr.isatty():
        return (lambda _msg: None), (lambda: None)
    from rich.console import Console

    console = Console(stderr=True)
    status = console.status("diagnose: starting")
    status.start()
    t0 = time.perf_counter()

    def update(msg: str) -> None:
        status.update(f"diagnose [{time.perf_counter() - t0:5.1f} s]: {msg}")

    return update, status.stop


def run_generate(params_file: Path, out: str) -> None:
    """``cabledamp generate --params FILE --out DIR`` in a child process (raises on failure)."""
    cmd = [sys.executable, "-m", "cabledamp.cli", "generate", "--params", str(params_file)]
    proc = subprocess.run(cmd + ["--out", out], capture_output=True, text=True)
    if proc.returncode != 0:
        raise InputError(
            str(params_file),
            None,
            f"cabledamp generate failed ({proc.stderr.strip() or proc.stdout.strip()})",
        )
    print(proc.stdout.strip())


def run(args: argparse.Namespace) -> int:
    """Diagnose the record; print the ranking and the result."""
    from cabledamp.diagnosis.workflow import diagnose

    if args.blocks < 4 or args.blocks % 2:
        raise InputError("--blocks", "blocks", "must be an even number >= 4")
    params = params_from(args)
    record = read_record(args.data)
    update, stop = _progress()
    t0 = time.perf_counter()
    try:
        diag = diagnose(
            record.columns, params, source=str(args.data), progress=update, n_blocks=args.blocks
        )
    finally:
        stop()
    seconds = time.perf_counter() - t0
    print(f"{'candidate':<20} {'held-out gap':>12} {'improvement':>12} {'threshold':>10}")
    print(f"{'(paper model)':<20} {diag.gap_before:>12.4f}")
    for c in diag.ranking:
        print(f"{c.name:<20} {c.gap:>12.4f} {c.improvement:>+12.3f} {c.threshold:>10.2f}")
    chosen = diag.chosen
    print(f"\nmissing effect: {diag.missing_effect}")
    print(f"gap before {diag.gap_before:.4f}, after {diag.gap_after:.4f} (held-out x_n)")
    for k, v in chosen.effect_params.items():
        err = f" +/- {chosen.std[k]:.2g}" if k in chosen.std else ""
        print(f"  {k} = {v:.5g}{err}")
    print(f"({seconds:.1f} s)")
    result = diag.as_json()
    result["seconds"] = seconds
    header = (
        f"cabledamp diagnose --data {args.data}: missing effect {diag.missing_effect}, "
        f"held-out gap {diag.gap_before:.4f} -> {diag.gap_after:.4f}"
    )
    if args.out_params:
        write_atomic(args.out_params, to_toml(diag.parameters, header=header))
        result["parameter_file"] = args.out_params
    if args.report:
        from cabledamp.reports.diagnosis import write_report

        result["report"] = str(write_report(diag, args.report))
        print(f"report: {result['report']}")
    if args.generate:
        if args.out_params:
            run_generate(Path(args.out_params), args.generate)
        else:
            fd, tmp = tempfile.mkstemp(suffix=".toml", prefix="cabledamp-extended-")
            os.close(fd)
            try:
                Path(tmp).write_text(to_toml(diag.parameters, header=header), encoding="utf-8")
                run_generate(Path(tmp), args.generate)
            finally:
                Path(tmp).unlink(missing_ok=True)
        result["generated"] = args.generate
    write_json(args.json, result)
    return 0
