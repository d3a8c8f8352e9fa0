"""Timing, calibration and a confusion matrix of `cabledamp diagnose`.

Run:
  .venv/bin/python benchmarks/bench_diagnose.py                 # wall time, 40 s record at 1 kHz
  .venv/bin/python benchmarks/bench_diagnose.py --calibrate 10  # thresholds from clean records
  .venv/bin/python benchmarks/bench_diagnose.py --confusion 4   # 4 records per hidden effect

Timing: `cabledamp diagnose` in a fresh process (Python start, imports, CSV read, the whole
workflow; --report adds the plots) on records written by `cabledamp simulate-experiment`.
Calibration: effect-free records of the hidden-effect family (`cabledamp.diagnosis.cases`, seeds
other than the test's); for each candidate the largest held-out improvement it reached on noise
alone.  Prints Markdown.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np


def wall(cmd: list[str]) -> tuple[float, float]:
    """Wall and child CPU seconds of a command."""
    c0 = os.times()
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    c1 = os.times()
    return time.perf_counter() - t0, (c1.children_user - c0.children_user) + (
        c1.children_system - c0.children_system
    )


def timing(repeat: int) -> None:
    from cabledamp.derivation.parameters import load_params, to_toml

    tmp = tempfile.mkdtemp()
    py = [sys.executable, "-m", "cabledamp.cli"]
    rows = []
    for effect, extra in (("none", {}), ("measurement_delay", {"tau_d": 3e-3})):
        params = load_params()
        params.update(extra)
        pfile = os.path.join(tmp, f"{effect}.toml")
        with open(pfile, "w") as fh:
            fh.write(to_toml(params))
        rec = os.path.join(tmp, f"{effect}.csv")
        subprocess.run(
            py
            + ["simulate-experiment", "--params", pfile, "--experiment", "drive1"]
            + ["--duration", "40", "--out", rec],
            check=True,
            capture_output=True,
        )
        cmd = py + ["diagnose", "--data", rec, "--json", os.path.join(tmp, "d.json")]
        runs = [wall(cmd) for _ in range(repeat)]
        rows.append((f"`cabledamp diagnose` 40 s record, hidden: {effect}", runs))
        cmd_r = cmd + ["--report", os.path.join(tmp, "rep")]
        rows.append((f"same with `--report` (3 PNGs), hidden: {effect}", [wall(cmd_r)]))
    print(f"| step | wall [s] (best of {repeat}) | CPU [s] |")
    print("| --- | ---: | ---: |")
    for name, runs in rows:
        best = min(runs)
        print(f"| {name} | {best[0]:.1f} | {best[1]:.1f} |")
    print(f"\n{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the end")


def calibrate(n: int, seed: int) -> None:
    from cabledamp.diagnosis.cases import make_case
    from cabledamp.diagnosis.workflow import THRESHOLD, diagnose

    rng = np.random.default_rng(seed)
    best: dict[str, list[tuple[float, float]]] = {}
    for _ in range(n):
        case = make_case("none", rng)
        diag = diagnose(case.columns, case.start)
        for c in diag.ranking:
            raw = 1.0 - c.gap / diag.gap_before
            best.setdefault(c.name, []).append((raw, c.improvement))
        print(f"clean record: named {diag.missing_effect}, gap {diag.gap_before:.4f}", flush=True)
    print(
        f"\n| candidate | largest 1 - gap/gap_before on {n} clean records | largest penalized "
        "improvement | threshold |"
    )
    print("| --- | ---: | ---: | ---: |")
    for name, vals in best.items():
        raw = max(v[0] for v in vals)
        pen = max(v[1] for v in vals)
        print(f"| `{name}` | {raw:+.4f} | {pen:+.4f} | {THRESHOLD[name]:.2f} |")


def confusion(n: int, seed: int) -> None:
    from cabledamp.derivation.effects import EFFECT_NAMES
    from cabledamp.diagnosis.cases import confusion_matrix, format_confusion, make_case
    from cabledamp.diagnosis.workflow import diagnose

    rng = np.random.default_rng(seed)
    pairs = []
    t0 = time.perf_counter()
    for _ in range(n):
        for effect in ("none", *EFFECT_NAMES):
            case = make_case(effect, rng)
            diag = diagnose(case.columns, case.start)
            pairs.append((effect, diag.missing_effect))
            print(
                f"{effect:<18} -> {diag.missing_effect:<18} gap {diag.gap_before:.4f} -> "
                f"{diag.gap_after:.4f}",
                flush=True,
            )
    print(f"\n{len(pairs)} records, {time.perf_counter() - t0:.0f} s\n")
    print(format_confusion(*confusion_matrix(pairs)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--calibrate", type=int, metavar="N", help="N clean records")
    ap.add_argument("--confusion", type=int, metavar="N", help="N records per hidden effect")
    ap.add_argument("--seed", type=int, default=777)
    args = ap.parse_args()
    if args.calibrate:
        calibrate(args.calibrate, args.seed)
    elif args.confusion:
        confusion(args.confusion, args.seed)
    else:
        timing(args.repeat)


if __name__ == "__main__":
    main()
