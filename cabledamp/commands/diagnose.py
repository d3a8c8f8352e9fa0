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
from typing import TYPE_CHECKING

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

if TYPE_CHECKING:
    from cabledamp.diagnosis.result import Diagnosis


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
    parser.add_argument(
        "--controller",
        metavar="DIR",
        help="the generated folder whose controller ran (a closed-loop shaker record, Sec. 4): "
        "the model is run in closed loop with it; --params defaults to DIR's parameter set",
    )
    declare_paths(parser, inputs=["data"], files=["out_params"], dirs=["report", "generate"])


def _progress() -> tuple[Callable[[str], None], Callable[[], None]]:
    """A spinner with the current step on stderr when it is a terminal, and one line per
    refit candidate; silent otherwise."""
    if not sys.stderr.isatty():
        return (lambda _msg: None), (lambda: None)
    from rich.console import Console

    console = Console(stderr=True, highlight=False)
    status = console.status("diagnose: starting")
    status.start()
    t0 = time.perf_counter()

    def update(msg: str) -> None:
        stamp = f"diagnose [{time.perf_counter() - t0:5.1f} s]"
        if msg.startswith("result: "):
            console.print(f"{stamp} {msg[len('result: ') :]}", markup=False)
        else:
            status.update(f"{stamp}: {msg}")

    return update, status.stop


def _diagnose_safely(
    args: argparse.Namespace, columns: dict, params: dict, update: Callable[[str], None]
) -> Diagnosis:
    """The workflow; any failure it did not foresee becomes one line (exit 2), never a
    traceback."""
    from cabledamp.diagnosis.workflow import diagnose

    try:
        return diagnose(
            columns, params, source=str(args.data), progress=update, n_blocks=args.blocks
        )
    except InputError:
        raise
    except Exception as err:  # noqa: BLE001 - the command reports, it does not crash
        raise InputError(
            str(args.data),
            None,
            f"the diagnosis failed on this record ({type(err).__name__}: {err}); check the "
            "units and the geometry in the parameter file",
        ) from err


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


def write_outputs(
    args: argparse.Namespace,
    parameters: dict,
    header: str,
    result: dict,
    report: Callable[[Path], Path],
) -> None:
    """--out-params, --report (written by ``report``), --generate and --json of a diagnosis."""
    if args.out_params:
        write_atomic(args.out_params, to_toml(parameters, header=header))
        result["parameter_file"] = args.out_params
    if args.report:
        result["report"] = str(report(Path(args.report)))
        print(f"report: {result['report']}")
    if args.generate:
        generate_extended(args, parameters, header)
        result["generated"] = args.generate
    write_json(args.json, result)


def generate_extended(args: argparse.Namespace, params: dict, header: str) -> None:
    """``--generate DIR``: the code of the extended model (from --out-params when written)."""
    if args.out_params:
        run_generate(Path(args.out_params), args.generate)
        return
    fd, tmp = tempfile.mkstemp(suffix=".toml", prefix="cabledamp-extended-")
    os.close(fd)
    try:
        Path(tmp).write_text(to_toml(params, header=header), encoding="utf-8")
        run_generate(Path(tmp), args.generate)
    finally:
        Path(tmp).unlink(missing_ok=True)


def run(args: argparse.Namespace) -> int:
    """Diagnose the record; print the ranking and the result."""
    if args.blocks < 4 or args.blocks % 2:
        raise InputError("--blocks", "blocks", "must be an even number >= 4")
    if args.controller:
        from cabledamp.commands.diagnose_loop import run_closed_loop

        update, stop = _progress()
        try:
            return run_closed_loop(args, update)
        finally:
            stop()
    params = params_from(args)
    record = read_record(args.data)
    update, stop = _progress()
    t0 = time.perf_counter()
    try:
        diag = _diagnose_safely(args, record.columns, params, update)
    finally:
        stop()
    seconds = time.perf_counter() - t0
    try:
        return _report(args, diag, seconds)
    except InputError:
        raise
    except Exception as err:  # noqa: BLE001 - the command reports, it does not crash
        raise InputError(
            str(args.data), None, f"writing the results failed ({type(err).__name__}: {err})"
        ) from err


def _report(args: argparse.Namespace, diag: Diagnosis, seconds: float) -> int:
    """Print the rounds and the result; write the JSON, parameter file, report, code."""
    for k, st in enumerate(diag.steps, start=1):
        label = " + ".join(st.effects) or "paper model"
        print(f"round {k}: candidates added to {label} (held-out gap {st.gap:.4f})")
        print(f"  {'candidate':<20} {'held-out gap':>12} {'improvement':>12} {'threshold':>10}")
        for c in st.ranking:
            note = "passes" if c.passes else (c.note or "")
            if c.status == "failed":
                print(f"  {c.name:<20} {'failed':>12} {'':>12} {c.threshold:>10.2f}  {note}")
                continue
            print(
                f"  {c.name:<20} {c.gap:>12.4f} {c.improvement:>+12.3f} "
                f"{c.threshold:>10.2f}  {note}"
            )
    final = diag.final
    names = ", ".join(diag.missing_effects) or "none"
    print(f"\nmissing effects: {names}")
    print("held-out gap (x_n): " + " -> ".join(f"{g['gap']:.4f}" for g in diag.gap_sequence()))
    floor = diag.noise.gap_floor
    print(f"noise floor of this record: {floor:.4f}")
    for key, v in final.effect_params.items():
        err = f" +/- {final.std[key]:.2g}" if key in final.std else ""
        print(f"  {key} = {v:.5g}{err}")
    if diag.rest is not None:
        bands = ", ".join(f"{a:.1f}-{b:.1f} Hz" for a, b in diag.rest.frequency_bands_hz)
        print(f"unexplained rest: in the {diag.rest.equation} equation; {bands or '-'}")
        print(f"  gap with the named effects {diag.unexplained_gap:.4f}")
    for t in diag.discovered:
        if t.failed:
            print(f"term search failed: {t.failed}")
            continue
        where = "in the parameter file" if t.in_parameter_file else "reported only"
        print(f"discovered term ({t.equation}): {t.expression}")
        print(f"  held-out gap {t.gap_after:.4f} ({where})")
    print(f"({seconds:.1f} s)")
    result = diag.as_json()
    result["seconds"] = seconds
    header = (
        f"cabledamp diagnose --data {args.data}: missing effects {names}, "
        f"held-out gap {diag.gap_before:.4f} -> {diag.gap_after:.4f}"
    )
    from cabledamp.reports.diagnosis import write_report

    write_outputs(args, diag.parameters, header, result, lambda out: write_report(diag, out))
    return 0
