"""What a slack cable's free drive makes of the current sensor's offset drift.

Run:
  .venv/bin/python benchmarks/bench_free_drive.py --calibrate 8

The slack records of `bench_diagnose.py --calibrate N` (the calibration family of
`stands.cases`, seed 777) are generated twice: as they are, and with the current
sensors' offset drift left out of the generator (everything else, noise included, the same).
For each, `diagnose`'s answer and its final gap over the noise floor, and how far a low-pass
of the swept drive's measured current (what a drift estimate from the record alone would
read) is from the drift that was added.  Writes the table to
benchmarks/results/diagnose-free-drive.md (--name).
"""

from __future__ import annotations

import argparse
from unittest import mock

import numpy as np
from results_file import write

from cabledamp.diagnosis.workflow import diagnose
from cabledamp.numerics import experiments
from cabledamp.numerics.signals import DRIFT_CUTOFF, lowpass
from stands.cases import Case, calibration_cases


def slack_cases(n: int, seed: int) -> list[Case]:
    """The slack records of the calibration run (n per family, the families in its order)."""
    out: list[Case] = []
    for case in calibration_cases(n, seed):
        if case.effect == "cable_slack":
            out.append(case)
        elif out:
            break
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--calibrate", type=int, default=8, metavar="N", help="records per family")
    ap.add_argument("--seed", type=int, default=777)
    ap.add_argument("--name", default="diagnose-free-drive", help="benchmarks/results/NAME.md")
    args = ap.parse_args()
    table: list[str] = []

    def out(text: str) -> None:
        print(text, flush=True)
        table.append(text)

    with_drift = slack_cases(args.calibrate, args.seed)
    with mock.patch.object(experiments, "CURRENT_DRIFT", 0.0):
        without = slack_cases(args.calibrate, args.seed)
    out(
        "| record | answer | final gap / floor | without the drift: answer | final gap / floor "
        f"| swept drive's drift RMS [mA] | its current below {DRIFT_CUTOFF} Hz RMS [mA] |"
    )
    out("| ---: | --- | ---: | --- | ---: | ---: | ---: |")
    for k, (a, b) in enumerate(zip(with_drift, without, strict=True)):
        rows = []
        for case in (a, b):
            d = diagnose(case.columns, case.start)
            rows.append((",".join(d.missing_effects), d.noise.final_gap_over_floor))
        col = f"i{a.drive}"
        drift = a.columns[col] - b.columns[col]
        fs = 1.0 / float(a.columns["t"][1] - a.columns["t"][0])
        slow = lowpass(a.columns[col] - np.mean(a.columns[col]), fs, DRIFT_CUTOFF)
        out(
            f"| {k + 1} | {rows[0][0]} | {rows[0][1]:.2f} | {rows[1][0]} | {rows[1][1]:.2f} | "
            f"{1e3 * np.std(drift):.1f} | {1e3 * np.std(slow):.0f} |"
        )
    title = f"A slack cable's free drive and the current sensors' drift, seed {args.seed}"
    print(f"written {write(args.name, title, table)}")


if __name__ == "__main__":
    main()
