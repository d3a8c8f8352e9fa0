"""``cabledamp simulate-experiment``: records of the paper's experiments from the nonlinear model.

``--experiment drive1|drive2`` writes a sweep-cosine record (record-format columns t, i1, i2, phi1,
phi2, x, x_n, w); ``--experiment decay`` a free-decay accelerometer record (t, a).  Effects are
switched on by their keys in the parameter file.
"""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING

from cabledamp.commands.common import (
    OUTPUT_FILE,
    add_json_option,
    add_params_option,
    add_path_option,
    params_from,
    warn,
    write_json,
)
from cabledamp.core.errors import InputError
from cabledamp.core.params import PARAMETER_NAMES, controller_setting
from cabledamp.core.records import write_record
from cabledamp.derivation.effects import active_effects

if TYPE_CHECKING:
    import numpy as np


def doubts(
    params: dict[str, float],
    drive: int,
    t: np.ndarray,
    u: np.ndarray,
    effects: list[str],
    amplitude: float,
    check_cables: bool,
) -> list[str]:
    """What a user should know about a sweep request: currents beyond i_max, pushing cables,
    a cable_slack effect this record cannot reveal (the effect-free model, Eqs. (1)-(6))."""
    import numpy as np

    from cabledamp.numerics.simulate import cable_forces, simulate

    out = []
    i_max = controller_setting(params, "i_max")
    peak = float(np.max(np.abs(u)))
    if peak > i_max:
        out.append(
            f"the currents reach {peak:.3g} A, beyond the drives' limit i_max = {i_max:g} A; "
            f"a real stand saturates there (lower --amplitude)"
        )
    if not (check_cables or "cable_slack" in effects):
        return out
    base = {k: v for k, v in params.items() if k in PARAMETER_NAMES or k == "F_pre"}
    forces = cable_forces(base, simulate(base, t, u))
    low = forces.min(axis=0)
    f_pre = float(np.mean(forces[0]))
    worst = int(np.argmin(low))
    reach = amplitude * f_pre / max(f_pre - float(low[worst]), 1e-12)
    if low[worst] < 0.0 and "cable_slack" not in effects:
        out.append(
            f"cable {worst + 1} would push (lowest tension {low[worst]:.3g} N) in the model, "
            f"which a real cable cannot; keep --amplitude below about {reach:.3g} A, or set "
            "cable_slack = true"
        )
    if "cable_slack" in effects and low.min() > 0.0:
        out.append(
            f"cable_slack is on, but the cables never slacken in this record (lowest tension "
            f"{low.min():.3g} N): diagnose cannot reveal the effect from it; an --amplitude "
            f"above about {reach:.3g} A slackens cable {worst + 1}"
        )
    return out


def shaker_record(
    args: argparse.Namespace, params: dict[str, float]
) -> tuple[dict[str, np.ndarray], dict[str, object]]:
    """The Sec. 4 record: the controller of --controller DIR (else designed for --params)."""
    from cabledamp.control.embedded import design_embedded_controller
    from cabledamp.control.shaker import ShakerTest, shaker_experiment

    if args.controller:
        from cabledamp.reports.controller_folder import load_controller_folder

        folder = load_controller_folder(args.controller)
        for note in folder.notes:
            warn(args, note)
        ctrl = folder.ctrl
    else:
        ctrl = design_embedded_controller(params)
    fs = 1.0 / float(ctrl.Ts)
    if args.fs is not None and abs(args.fs - fs) > 1e-6 * fs:
        raise InputError(
            "--fs", None, f"the shaker test samples at the controller's rate, {fs:g} Hz; drop --fs"
        )
    test = ShakerTest(
        duration=args.duration or 24.0,
        amplitude=1.5 if args.amplitude is None else args.amplitude,
        f0=args.f0,
        f1=20.0 if args.f1 is None else args.f1,
    )
    rec = shaker_experiment(params, ctrl, test, noise=args.noise, seed=args.seed)
    info: dict[str, object] = {
        "fs": fs,
        "amplitude_n": test.amplitude,
        "f0": test.f0,
        "f1": test.f1,
        "lead_in_s": test.lead_in,
        "controller": args.controller or "designed for --params",
    }
    return rec, info


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    parser.add_argument(
        "--experiment",
        required=True,
        choices=("drive1", "drive2", "decay", "shaker"),
        help="which test (shaker: Sec. 4, the embedded controller running, a tip force sweep)",
    )
    add_path_option(
        parser, "--out", OUTPUT_FILE, required=True, metavar="D.csv", help="record to write (CSV)"
    )
    parser.add_argument(
        "--duration", type=float, help="seconds (default 60 sweep, 10 decay, 24 shaker)"
    )
    parser.add_argument(
        "--fs", type=float, help="sampling rate, Hz (default 1000; shaker: the controller's)"
    )
    parser.add_argument("--seed", type=int, default=0, help="noise seed")
    parser.add_argument("--noise", type=float, default=1.0, help="noise scale, 0 = clean")
    parser.add_argument("--f0", type=float, default=0.5, help="sweep start frequency, Hz")
    parser.add_argument(
        "--f1", type=float, help="sweep end frequency, Hz (default 30; shaker 20, Sec. 4)"
    )
    parser.add_argument(
        "--sweep", choices=("logarithmic", "linear"), default="logarithmic", help="sweep law"
    )
    parser.add_argument(
        "--amplitude",
        type=float,
        help="sweep current amplitude, A (default: the largest that keeps both cables taut); "
        "shaker: the tip force amplitude, N (default 1.5)",
    )
    parser.add_argument(
        "--controller",
        metavar="DIR",
        help="shaker: the generated folder whose controller runs (default: the controller "
        "'cabledamp generate' makes for --params)",
    )
    parser.add_argument(
        "--preload",
        type=float,
        help="cable preload tension, N (default: the parameter F_pre, else 20)",
    )
    parser.add_argument(
        "--offset", type=float, default=4.42e-3, help="accelerometer offset, V (decay)"
    )
    add_json_option(parser)


def run(args: argparse.Namespace) -> int:
    """Simulate, write the record atomically, print a one-line summary."""
    from cabledamp.numerics.experiments import (
        decay_experiment,
        preload_currents,
        sample_grid,
        sweep_currents,
        sweep_experiment,
        taut_amplitude,
    )

    if args.seed < 0:
        raise InputError("--seed", None, "must be a non-negative integer")
    params = params_from(args)
    effects = list(active_effects(params))
    info: dict[str, object] = {"experiment": args.experiment, "out": args.out}
    fs = args.fs or 1000.0
    if args.experiment == "shaker":
        rec, more = shaker_record(args, params)
        info.update(more)
        fs = float(more["fs"])
    elif args.experiment == "decay":
        rec = decay_experiment(
            params,
            duration=args.duration or 10.0,
            fs=fs,
            noise=args.noise,
            seed=args.seed,
            offset=args.offset,
        )
    else:
        drive = 1 if args.experiment == "drive1" else 2
        duration = args.duration or 60.0
        amplitude = args.amplitude
        if amplitude is not None and not (math.isfinite(amplitude) and amplitude > 0):
            raise InputError("--amplitude", None, "must be a positive current in A")
        grid = sample_grid(duration, fs)
        f1 = 30.0 if args.f1 is None else args.f1
        if amplitude is None:
            amplitude = taut_amplitude(params, drive, grid, args.f0, f1, args.preload, args.sweep)
        u = sweep_currents(params, drive, grid, args.f0, f1, amplitude, args.preload, args.sweep)
        warnings = doubts(
            params, drive, grid, u, effects, amplitude, check_cables=args.amplitude is not None
        )
        rec = sweep_experiment(
            params,
            drive,
            duration=duration,
            fs=fs,
            f0=args.f0,
            f1=f1,
            amplitude=amplitude,
            preload=args.preload,
            noise=args.noise,
            seed=args.seed,
            method=args.sweep,
        )
        i_pre = preload_currents(params, args.preload)
        info.update(
            {
                "drive": drive,
                "preload_currents": list(i_pre),
                "amplitude": amplitude,
                "f0": args.f0,
                "f1": f1,
                "sweep": args.sweep,
                "warnings": warnings,
            }
        )
        for text in warnings:
            warn(args, text)
    write_record(args.out, rec)
    info.update(
        {
            "samples": len(rec["t"]),
            "fs": fs,
            "noise": args.noise,
            "seed": args.seed,
            "effects": effects,
            "columns": list(rec),
        }
    )
    print(
        f"wrote {args.out}: {args.experiment}, {len(rec['t'])} samples at {fs:g} Hz, "
        f"noise x{args.noise:g}, effects: {', '.join(effects) or 'none'}"
    )
    write_json(args.json, info)
    return 0
