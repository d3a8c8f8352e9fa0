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
from collections.abc import Callable
from typing import Any

from cabledamp.commands.common import params_from, warn
from cabledamp.commands.controller_folder import ControllerFolder, load_controller_folder
from cabledamp.core.errors import InputError
from cabledamp.core.records import read_record
from cabledamp.diagnosis.loop_damping import Damping
from cabledamp.diagnosis.loop_record import CHANNELS
from cabledamp.diagnosis.loop_workflow import LoopDiagnosis


def _plant_params(args: argparse.Namespace, folder: ControllerFolder) -> dict[str, float]:
    """The model to diagnose: --params when given, else the folder's own parameter set."""
    if getattr(args, "params", None) or getattr(args, "set", None):
        return params_from(args)
    return dict(folder.params)


def _diagnose(
    args: argparse.Namespace, folder: ControllerFolder, update: Callable[[str], None]
) -> LoopDiagnosis:
    from cabledamp.diagnosis.loop_workflow import diagnose_closed_loop

    record = read_record(args.data)
    try:
        return diagnose_closed_loop(
            record.columns,
            _plant_params(args, folder),
            folder.ctrl,
            source=str(args.data),
            progress=update,
            n_blocks=args.blocks,
        )
    except InputError:
        raise
    except Exception as err:  # noqa: BLE001 - the command reports, it does not crash
        raise InputError(
            str(args.data),
            None,
            f"the closed-loop diagnosis failed on this record ({type(err).__name__}: {err}); "
            "check that the record was taken with this controller running",
        ) from err


def _print_rounds(diag: LoopDiagnosis) -> None:
    for k, rnd in enumerate(diag.rounds, start=1):
        print(f"round {k}: {rnd.header()}")
        print(f"  {'candidate':<20} {'score':>8} {'improvement':>12}")
        for name, score, gain, verdict in rnd.rows():
            print(f"  {name:<20} {score:>8} {gain:>12}  {verdict}")


def _damping_lines(curves: list[Damping]) -> list[str]:
    out = ["|x_n/w| (dB re 1 m/N): peak in 0.5-20 Hz, mean over 2-15 Hz"]
    for d in curves:
        out.append(f"  {d.label:<34} {d.peak_db:7.1f} at {d.peak_hz:5.2f} Hz {d.mean_db:8.1f}")
    return out


def run_closed_loop(args: argparse.Namespace, update: Callable[[str], None]) -> int:
    """Diagnose a closed-loop record; print and write the results."""
    from cabledamp.diagnosis.loop_damping import damping_curves, redesigned

    folder = load_controller_folder(args.controller)
    for note in folder.notes:
        warn(args, note)
    t0 = time.perf_counter()
    diag = _diagnose(args, folder, update)
    curves = damping_curves(diag)
    if args.out_params:
        update("re-designing the controller for the corrected model")
        curves.append(redesigned(diag))
    seconds = time.perf_counter() - t0
    ctrl = folder.ctrl
    print(
        f"closed loop with the controller of {folder.path} (Ts {ctrl.Ts * 1e3:g} ms, "
        f"{ctrl.n_delay} sample(s) of I/O delay)"
    )
    floors = "  ".join(f"{c} {g:.3f}" for c, g in zip(CHANNELS, diag.noise.gap_floor, strict=True))
    print(f"noise floor of this record (held-out gap per channel): {floors}")
    _print_rounds(diag)
    names = ", ".join(diag.missing_effects) or "none"
    print(f"\nmissing effects: {names}")
    print(f"held-out gap (x_n): {diag.gap_before:.4f} -> {diag.gap_after:.4f}")
    print(
        f"held-out score (1 = the record's noise): {diag.baseline.score:.3f} -> "
        f"{diag.final.score:.3f}"
    )
    for key in diag.final.free:
        err = f" +/- {diag.final.std[key]:.2g}" if key in diag.final.std else ""
        print(f"  {key} = {diag.final.params[key]:.5g}{err}")
    print("\n".join(_damping_lines(curves)))
    print(f"({seconds:.1f} s)")
    return _write(args, diag, curves, seconds, names)


def _write(
    args: argparse.Namespace,
    diag: LoopDiagnosis,
    curves: list[Damping],
    seconds: float,
    names: str,
) -> int:
    result: dict[str, Any] = diag.as_json()
    result["closed_loop"]["damping"] = {d.label: d.as_json() for d in curves}
    result["seconds"] = seconds
    header = (
        f"cabledamp diagnose --data {args.data} --controller {args.controller}: missing "
        f"effects {names}, held-out gap {diag.gap_before:.4f} -> {diag.gap_after:.4f}"
    )
    from cabledamp.commands.diagnose import write_outputs
    from cabledamp.reports.loop_diagnosis import write_loop_report

    write_outputs(
        args, diag.parameters, header, result, lambda out: write_loop_report(diag, curves, out)
    )
    return 0
