"""``cabledamp simulate-experiment``: records of the paper's experiments from the nonlinear model.

``--experiment drive1|drive2`` writes a sweep-cosine record (record-format columns t, i1, i2, phi1,
phi2, x, x_n, w); ``--experiment decay`` a free-decay accelerometer record (t, a).  Effects are
switched on by their keys in the parameter file.
"""

from __future__ import annotations

import argparse

from cabledamp.commands.common import (
    OUTPUT_FILE,
    add_json_option,
    add_params_option,
    add_path_option,
    params_from,
    write_json,
)
from cabledamp.core.records import write_record
from cabledamp.derivation.effects import active_effects


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the command."""
    add_params_option(parser)
    parser.add_argument(
        "--experiment", required=True, choices=("drive1", "drive2", "decay"), help="which test"
    )
    add_path_option(
        parser, "--out", OUTPUT_FILE, required=True, metavar="D.csv", help="record to write (CSV)"
    )
    parser.add_argument("--duration", type=float, help="seconds (default 60 sweep, 10 decay)")
    parser.add_argument("--fs", type=float, default=1000.0, help="sampling rate, Hz")
    parser.add_argument("--seed", type=int, default=0, help="noise seed")
    parser.add_argument("--noise", type=float, default=1.0, help="noise scale, 0 = clean")
    parser.add_argument("--f0", type=float, default=0.5, help="sweep start frequency, Hz")
    parser.add_argument("--f1", type=float, default=30.0, help="sweep end frequency, Hz")
    parser.add_argument(
        "--sweep", choices=("logarithmic", "linear"), default="logarithmic", help="sweep law"
    )
    parser.add_argument(
        "--amplitude",
        type=float,
        help="sweep current amplitude, A (default: the largest that keeps both cables taut)",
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
        sweep_experiment,
        taut_amplitude,
    )

    params = params_from(args)
    effects = list(active_effects(params))
    info: dict[str, object] = {"experiment": args.experiment, "out": args.out}
    if args.experiment == "decay":
        rec = decay_experiment(
            params,
            duration=args.duration or 10.0,
            fs=args.fs,
            noise=args.noise,
            seed=args.seed,
            offset=args.offset,
        )
    else:
        drive = 1 if args.experiment == "drive1" else 2
        duration = args.duration or 60.0
        amplitude = args.amplitude
        if amplitude is None:
            grid = sample_grid(duration, args.fs)
            amplitude = taut_amplitude(
                params, drive, grid, args.f0, args.f1, args.preload, args.sweep
            )
        rec = sweep_experiment(
            params,
            drive,
            duration=duration,
            fs=args.fs,
            f0=args.f0,
            f1=args.f1,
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
                "f1": args.f1,
                "sweep": args.sweep,
            }
        )
    write_record(args.out, rec)
    info.update(
        {
            "samples": len(rec["t"]),
            "fs": args.fs,
            "noise": args.noise,
            "seed": args.seed,
            "effects": effects,
            "columns": list(rec),
        }
    )
    print(
        f"wrote {args.out}: {args.experiment}, {len(rec['t'])} samples at {args.fs:g} Hz, "
        f"noise x{args.noise:g}, effects: {', '.join(effects) or 'none'}"
    )
    write_json(args.json, info)
    return 0
